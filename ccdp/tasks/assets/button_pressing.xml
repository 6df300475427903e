<!-- button_pressing (BP): a finger over a flat panel and one spring-loaded
     button hidden somewhere in the unit search square [-0.5, 0.5]^2.

     Units: metres, kilograms, seconds. The panel's top surface is z = 0.

     finger_mount  a weld-to-world carrier whose body_pos the task sets to the
                   press target (x, y): the free-space move is kinematic.
     finger        slides along z under a force-limited position actuator; its
                   tip is a sphere (radius 0.03) that collides with the panel
                   and with the button cap.
     button_base   static; the task moves it (body_pos) to the hidden position.
     button_cap    a cylinder (radius 0.10, top 0.02 above the panel) on a
                   preloaded spring slide joint with 0.015 of travel.

     Collision bits: panel 1, cap 2, finger tip 3, so the finger touches both
     while the cap passes through the panel (it sinks into its housing).
     Numbers here must agree with the constants in button_pressing.py (a test
     checks it). -->
<mujoco model="button_pressing">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.002" integrator="implicitfast" gravity="0 0 -9.81"/>
  <visual>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="2048"/>
    <headlight ambient=".25 .25 .25" diffuse=".25 .25 .25" specular=".05 .05 .05"/>
  </visual>
  <default>
    <geom solref="0.005 1" solimp="0.95 0.99 0.001"/>
    <joint solreflimit="0.005 1" solimplimit="0.95 0.99 0.001"/>
  </default>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1=".55 .65 .78" rgb2=".12 .14 .18" width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" rgb1=".80 .82 .85" rgb2=".74 .76 .80" width="256" height="256"/>
    <material name="panel" texture="grid" texrepeat="6 6" specular=".2"/>
    <material name="area" rgba=".93 .90 .80 1"/>
    <material name="housing" rgba=".15 .15 .17 1"/>
    <material name="cap" rgba=".85 .12 .10 1" specular=".5" shininess=".6"/>
    <material name="finger" rgba=".20 .45 .90 1" specular=".4"/>
  </asset>
  <worldbody>
    <light name="key" directional="true" pos="0.5 -0.6 2" dir="-0.25 0.3 -1" diffuse=".55 .55 .55" specular=".2 .2 .2" castshadow="true"/>
    <camera name="overview" pos="0 -1.55 1.45" xyaxes="1 0 0 0 0.68 0.73" fovy="40"/>
    <camera name="top" pos="0 0 2.0" xyaxes="1 0 0 0 1 0" fovy="45"/>

    <geom name="panel" type="box" pos="0 0 -0.02" size="0.65 0.65 0.02" material="panel"
          contype="1" conaffinity="1"/>
    <!-- the search area, drawn flush on the panel (visual only) -->
    <geom name="area" type="box" pos="0 0 0.0002" size="0.5 0.5 0.0002" material="area"
          contype="0" conaffinity="0"/>

    <body name="button_base" pos="0 0 0">
      <geom name="housing" type="cylinder" pos="0 0 0.0006" size="0.112 0.0006" material="housing"
            contype="0" conaffinity="0"/>
      <body name="button_cap" pos="0 0 0">
        <inertial pos="0 0 0.005" mass="0.05" diaginertia="2e-4 2e-4 2e-4"/>
        <!-- qpos 0: up (resting on its upper stop, preloaded by springref); -0.015: fully pressed -->
        <joint name="button" type="slide" axis="0 0 1" range="-0.015 0" limited="true"
               stiffness="150" springref="0.01" damping="1.0"/>
        <geom name="cap" type="cylinder" pos="0 0 0.0025" size="0.1005 0.0175" material="cap"
              contype="2" conaffinity="2"/>
      </body>
    </body>

    <body name="finger_mount" pos="0 0 0">
      <body name="finger" pos="0 0 0" gravcomp="1">
        <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
        <!-- qpos = height of the tip sphere's centre above the panel -->
        <joint name="finger_z" type="slide" axis="0 0 1" range="-0.05 0.5" limited="true" damping="8"/>
        <geom name="tip" type="sphere" size="0.03" material="finger" contype="3" conaffinity="3"/>
        <geom name="rod" type="capsule" fromto="0 0 0.03 0 0 0.33" size="0.014" material="finger"
              contype="0" conaffinity="0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <!-- presses with at most 8 N, well above the spring's 3.75 N at full travel -->
    <position name="press" joint="finger_z" kp="400" forcerange="-8 8" forcelimited="true"
              ctrlrange="-0.05 0.5" ctrllimited="true"/>
  </actuator>
</mujoco>
