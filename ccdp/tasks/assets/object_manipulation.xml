<!-- object_manipulation (OM): two floating pinch grippers over a table move a
     box of hidden mass from a start pad to a goal pad.

     Units: metres, kilograms, seconds. The table top is z = 0 (a plane for
     collisions, a box below it for the picture).

     object        an 8 cm cube on a free joint, resting on the start pad
                   (-0.12, 0). Its mass (and inertia) is the hidden parameter:
                   the task writes body_mass / body_inertia per scene.
     right_hand,   floating grippers: three slide joints (x, y, z) whose
     left_hand     values are the palm's world position, position servos with
                   force limits, gravity compensated (the arm carries itself).
                   The palm box (4 cm cube) is the only colliding part (and
                   not while its grasp holds the object); the two fingers are
                   drawn only.
     right_grasp,  weld equalities (hand -> object), off in the model. The
     left_grasp    task switches one on (data.eq_active) when its hand's grip
                   is commanded and the palm is within reach of the object,
                   with relpose set to the current relative pose, and off on
                   release or when the grip slips (the load it carries exceeds
                   the grip limit; see ccdp/tasks/object_manipulation/).

     Collision bits: table and object contype 1 / conaffinity 1, palms
     contype 2 / conaffinity 1: palms touch the object and the table, never
     each other. Numbers here must agree with the constants in
     ccdp/tasks/object_manipulation/scene.py (a test checks it). -->
<mujoco model="object_manipulation">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.008" integrator="Euler" gravity="0 0 -9.81" cone="pyramidal"/>
  <visual>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="2048"/>
    <headlight ambient=".3 .3 .3" diffuse=".3 .3 .3" specular=".05 .05 .05"/>
  </visual>
  <default>
    <geom solref="0.02 1" solimp="0.9 0.95 0.001" friction="0.5 0.005 0.0001"/>
    <default class="hand">
      <joint type="slide" damping="40" limited="true"/>
      <geom contype="0" conaffinity="0"/>
    </default>
  </default>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1=".55 .65 .78" rgb2=".12 .14 .18" width="256" height="256"/>
    <texture name="wood" type="2d" builtin="checker" rgb1=".62 .48 .34" rgb2=".58 .44 .31" width="256" height="256"/>
    <material name="table" texture="wood" texrepeat="4 3" specular=".1"/>
    <material name="start" rgba=".25 .45 .85 1"/>
    <material name="goal" rgba=".20 .70 .30 1"/>
    <material name="object" rgba=".85 .55 .15 1" specular=".3"/>
    <material name="right" rgba=".80 .20 .20 1" specular=".4"/>
    <material name="left" rgba=".25 .30 .80 1" specular=".4"/>
    <material name="metal" rgba=".7 .7 .72 1" specular=".6"/>
  </asset>
  <worldbody>
    <light name="key" directional="true" pos="0.3 -0.5 2" dir="0.1 0.2 -1" diffuse=".55 .55 .55" specular=".2 .2 .2" castshadow="true"/>
    <camera name="overview" pos="-0.5 -0.74 0.68" xyaxes="0.828 -0.561 0 0.311 0.460 0.832" fovy="42"/>
    <camera name="top" pos="0 0 1.2" xyaxes="1 0 0 0 1 0" fovy="40"/>

    <geom name="table" type="plane" size="0.45 0.35 0.01" material="table" contype="1" conaffinity="1"/>
    <geom name="table_body" type="box" pos="0 0 -0.03" size="0.45 0.35 0.0299" material="table" contype="0" conaffinity="0"/>
    <!-- the pads, drawn flush on the table (visual only): start (-0.12, 0), goal (+0.12, 0) -->
    <geom name="start_pad" type="cylinder" pos="-0.12 0 0.0005" size="0.06 0.0005" material="start" contype="0" conaffinity="0"/>
    <geom name="goal_pad" type="cylinder" pos="0.12 0 0.0005" size="0.06 0.0005" material="goal" contype="0" conaffinity="0"/>

    <body name="object" pos="-0.12 0 0.04">
      <freejoint name="object"/>
      <!-- mass and inertia are overwritten per scene (the hidden mass); inertia = m s^2 / 6 for the cube -->
      <inertial pos="0 0 0" mass="1.0" diaginertia="0.00106667 0.00106667 0.00106667"/>
      <geom name="object" type="box" size="0.04 0.04 0.04" material="object" contype="1" conaffinity="1"/>
    </body>

    <!-- the hands: body at the world origin, so the joint values are the palm centre's world position -->
    <body name="right_hand" pos="0 0 0" gravcomp="1">
      <inertial pos="0 0 0" mass="0.5" diaginertia="0.001 0.001 0.001"/>
      <joint name="right_x" class="hand" axis="1 0 0" range="-0.45 0.45"/>
      <joint name="right_y" class="hand" axis="0 1 0" range="-0.45 0.45"/>
      <joint name="right_z" class="hand" axis="0 0 1" range="0 0.5"/>
      <geom name="right_palm" type="box" size="0.02 0.02 0.02" material="right" contype="2" conaffinity="1"/>
      <geom name="right_wrist" class="hand" type="cylinder" fromto="0 0 0.02 0 0 0.16" size="0.012" material="metal"/>
      <geom name="right_finger_a" class="hand" type="box" pos="0.046 0 -0.032" size="0.004 0.012 0.017" material="metal"/>
      <geom name="right_finger_b" class="hand" type="box" pos="-0.046 0 -0.032" size="0.004 0.012 0.017" material="metal"/>
      <geom name="right_bar" class="hand" type="box" pos="0 0 -0.017" size="0.05 0.012 0.003" material="metal"/>
    </body>
    <body name="left_hand" pos="0 0 0" gravcomp="1">
      <inertial pos="0 0 0" mass="0.5" diaginertia="0.001 0.001 0.001"/>
      <joint name="left_x" class="hand" axis="1 0 0" range="-0.45 0.45"/>
      <joint name="left_y" class="hand" axis="0 1 0" range="-0.45 0.45"/>
      <joint name="left_z" class="hand" axis="0 0 1" range="0 0.5"/>
      <geom name="left_palm" type="box" size="0.02 0.02 0.02" material="left" contype="2" conaffinity="1"/>
      <geom name="left_wrist" class="hand" type="cylinder" fromto="0 0 0.02 0 0 0.16" size="0.012" material="metal"/>
      <geom name="left_finger_a" class="hand" type="box" pos="0.046 0 -0.032" size="0.004 0.012 0.017" material="metal"/>
      <geom name="left_finger_b" class="hand" type="box" pos="-0.046 0 -0.032" size="0.004 0.012 0.017" material="metal"/>
      <geom name="left_bar" class="hand" type="box" pos="0 0 -0.017" size="0.05 0.012 0.003" material="metal"/>
    </body>
  </worldbody>
  <equality>
    <weld name="right_grasp" body1="right_hand" body2="object" active="false" solref="0.02 1"/>
    <weld name="left_grasp" body1="left_hand" body2="object" active="false" solref="0.02 1"/>
  </equality>
  <actuator>
    <!-- position servos, 40 N per axis at most -->
    <position name="right_x" joint="right_x" kp="1000" forcerange="-40 40" forcelimited="true" ctrlrange="-0.45 0.45" ctrllimited="true"/>
    <position name="right_y" joint="right_y" kp="1000" forcerange="-40 40" forcelimited="true" ctrlrange="-0.45 0.45" ctrllimited="true"/>
    <position name="right_z" joint="right_z" kp="1000" forcerange="-40 40" forcelimited="true" ctrlrange="0 0.5" ctrllimited="true"/>
    <position name="left_x" joint="left_x" kp="1000" forcerange="-40 40" forcelimited="true" ctrlrange="-0.45 0.45" ctrllimited="true"/>
    <position name="left_y" joint="left_y" kp="1000" forcerange="-40 40" forcelimited="true" ctrlrange="-0.45 0.45" ctrllimited="true"/>
    <position name="left_z" joint="left_z" kp="1000" forcerange="-40 40" forcelimited="true" ctrlrange="0 0.5" ctrllimited="true"/>
  </actuator>
</mujoco>
