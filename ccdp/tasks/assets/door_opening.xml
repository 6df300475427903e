<!-- door_opening (DO): a floating hand holds the handle of a door whose opening
     mechanism is hidden. The door body carries FOUR mechanism joints: lift
     (slide +z), slide_left (slide -y), slide_right (slide +y) and pull (a hinge
     about a vertical axis at the door's +y edge that swings the door toward the
     robot, i.e. toward -x). The ranges below are the natural ones; per scenario
     the task locks three of them (range [0, 0]) and leaves only the true one free.
     The hand (three slide joints x, y, z with position servos) sits at the
     handle's rest position, so its joint values are its displacement from the
     handle's rest; a `connect` equality (the grasp: a ball-joint constraint, so
     the handle may turn with a swinging door) ties it to the handle.
     Collisions are off: the door is moved only through the grasp, and held only
     by its joint limits, damping and friction. Gravity is compensated on the
     moving bodies (a counterweighted door, a hand whose arm carries itself). -->
<mujoco model="door_opening">
  <option timestep="0.004" integrator="implicitfast">
    <flag contact="disable"/>
  </option>
  <visual>
    <global offwidth="800" offheight="600"/>
    <quality shadowsize="2048"/>
  </visual>
  <default>
    <geom contype="0" conaffinity="0"/>
    <!-- the mechanism joints: stiff limits (a locked joint barely yields under the hand's full pull) -->
    <default class="mechanism">
      <joint limited="true" solreflimit="0.008 1" solimplimit="0.95 0.99 0.001"/>
    </default>
  </default>
  <asset>
    <texture type="skybox" builtin="gradient" rgb1=".75 .82 .9" rgb2=".25 .3 .38" width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" rgb1=".9 .9 .88" rgb2=".8 .8 .78" width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="6 6"/>
    <material name="wood" rgba=".62 .42 .25 1"/>
    <material name="frame" rgba=".45 .45 .5 1"/>
    <material name="metal" rgba=".8 .8 .82 1" specular=".8" shininess=".8"/>
    <material name="hand" rgba=".15 .35 .85 1"/>
  </asset>
  <worldbody>
    <light pos="-1.5 -1.0 3" dir="0.4 0.3 -1" directional="true" diffuse=".7 .7 .7"/>
    <light pos="-2 1.5 2" dir="1 -0.6 -0.5" diffuse=".3 .3 .3"/>
    <camera name="overview" pos="-1.9 -1.5 1.45" xyaxes="0.62 -0.785 0 0.2 0.16 0.966"/>
    <geom name="floor" type="plane" size="3 3 0.01" material="floor"/>

    <!-- the static frame behind the door -->
    <geom name="post_left" type="box" pos="0.05 -0.42 0.75" size="0.025 0.04 0.75" material="frame"/>
    <geom name="post_right" type="box" pos="0.05 0.42 0.75" size="0.025 0.04 0.75" material="frame"/>
    <geom name="lintel" type="box" pos="0.05 0 1.52" size="0.025 0.46 0.04" material="frame"/>

    <!-- the door hangs from three nested carriages (rails), one per slide mechanism, so that the
         four mechanism joints are independent degrees of freedom (the carriages' own mass keeps the
         inertia matrix regular even though slide_left and slide_right share a line) -->
    <body name="lift_carriage" pos="0 0 0.65" gravcomp="1">
      <inertial pos="0 0 0" mass="0.3" diaginertia="0.01 0.01 0.01"/>
      <joint name="lift" class="mechanism" type="slide" axis="0 0 1" range="0 0.3" damping="8" frictionloss="3"/>
      <body name="left_carriage" gravcomp="1">
        <inertial pos="0 0 0" mass="0.3" diaginertia="0.01 0.01 0.01"/>
        <joint name="slide_left" class="mechanism" type="slide" axis="0 -1 0" range="0 0.3" damping="8" frictionloss="3"/>
        <body name="right_carriage" gravcomp="1">
          <inertial pos="0 0 0" mass="0.3" diaginertia="0.01 0.01 0.01"/>
          <joint name="slide_right" class="mechanism" type="slide" axis="0 1 0" range="0 0.3" damping="8" frictionloss="3"/>
          <!-- the door panel: 0.7 m wide (y) x 1.0 m tall (z), its -x face toward the robot -->
          <body name="door" gravcomp="1">
            <!-- an offset pivot hinge at the +y edge, in the handle's plane (x = -0.07), axis -z: positive
                 angles swing the free edge toward -x (the robot); range in degrees. In the handle's plane a
                 sideways push on the handle has no lever arm about the hinge, so it cannot swing the door. -->
            <joint name="pull" class="mechanism" type="hinge" pos="-0.07 0.35 0" axis="0 0 -1" range="0 80" damping="3" frictionloss="1.1"/>
            <geom name="panel" type="box" size="0.015 0.35 0.5" material="wood" mass="3"/>
            <geom name="stand_top" type="cylinder" fromto="-0.015 -0.25 0.1 -0.07 -0.25 0.1" size="0.008" material="metal" mass="0.02"/>
            <geom name="stand_bottom" type="cylinder" fromto="-0.015 -0.25 -0.1 -0.07 -0.25 -0.1" size="0.008" material="metal" mass="0.02"/>
            <geom name="knuckle_top" type="cylinder" fromto="-0.07 0.35 0.3 -0.07 0.35 0.42" size="0.012" material="metal" mass="0.02"/>
            <geom name="knuckle_bottom" type="cylinder" fromto="-0.07 0.35 -0.42 -0.07 0.35 -0.3" size="0.012" material="metal" mass="0.02"/>
            <geom name="leaf_top" type="box" pos="-0.04 0.34 0.36" size="0.03 0.008 0.05" material="metal" mass="0.02"/>
            <geom name="leaf_bottom" type="box" pos="-0.04 0.34 -0.36" size="0.03 0.008 0.05" material="metal" mass="0.02"/>
            <body name="handle" pos="-0.07 -0.25 0">
              <geom name="handle" type="cylinder" fromto="0 0 -0.11 0 0 0.11" size="0.013" material="metal" mass="0.1"/>
              <site name="handle" size="0.01" rgba="1 .2 .2 1"/>
            </body>
          </body>
        </body>
      </body>
    </body>

    <!-- the floating hand, placed at the handle's rest position (world -0.07, -0.25, 0.65) -->
    <body name="hand" pos="-0.07 -0.25 0.65" gravcomp="1">
      <joint name="hand_x" type="slide" axis="1 0 0" damping="20" range="-0.6 0.6" limited="true"/>
      <joint name="hand_y" type="slide" axis="0 1 0" damping="20" range="-0.6 0.6" limited="true"/>
      <joint name="hand_z" type="slide" axis="0 0 1" damping="20" range="-0.6 0.6" limited="true"/>
      <geom name="palm" type="box" pos="-0.045 0 0" size="0.02 0.045 0.045" material="hand" mass="0.6"/>
      <geom name="finger_left" type="box" pos="0 -0.03 0" size="0.03 0.008 0.035" material="hand" mass="0.1"/>
      <geom name="finger_right" type="box" pos="0 0.03 0" size="0.03 0.008 0.035" material="hand" mass="0.1"/>
      <geom name="wrist" type="cylinder" fromto="-0.065 0 0 -0.25 0 0" size="0.03" material="hand" mass="0.2"/>
      <site name="hand" size="0.01" rgba="0 1 0 1"/>
    </body>
  </worldbody>
  <equality>
    <!-- the grasp: hand and handle share the anchor point (soft enough that a locked door stays calm) -->
    <connect name="grasp" body1="hand" body2="handle" anchor="0 0 0" solref="0.01 1"/>
  </equality>
  <actuator>
    <position name="hand_x" joint="hand_x" kp="1000" ctrlrange="-0.6 0.6"/>
    <position name="hand_y" joint="hand_y" kp="1000" ctrlrange="-0.6 0.6"/>
    <position name="hand_z" joint="hand_z" kp="1000" ctrlrange="-0.6 0.6"/>
  </actuator>
</mujoco>
