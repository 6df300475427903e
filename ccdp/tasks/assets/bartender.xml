<!-- bartender (BT): a robot wrist carries a bottle over a bar table with four cups.

     Units: metres, kilograms, seconds, radians. The table top is z = 0.

     hand        the wrist: two slide joints x, y (position servos) at the fixed
                 height 0.36; its frame origin is the bottle's mouth.
     bottle      hangs from the hand on the hinge "tilt" (axis +y, through the
                 mouth): tilt 0 is upright (the bottle's axis points up, its body
                 below the mouth); positive tilt turns the mouth's axis toward +x,
                 so the bottle pours forward; its body swings up and back. A
                 position servo drives the tilt (real inertia and damping, so the
                 tilt lags the command).
     cup0..cup3  static glasses (radius 0.045, rim 0.10 above the table) that the
                 task moves (body_pos) to the scenario's positions; each holds a
                 visual "liquid" cylinder whose height the task sets from the
                 cup's level.
     puddle      a visual disc on the table where spilled liquid lands.

     The liquid itself is a geometric flow model in ccdp/tasks/bartender/flow.py
     (outflow from the tilt joint's angle, ballistic stream from the mouth);
     nothing here collides (contacts are off), gravity is compensated on the
     moving bodies (an arm that carries its load). Numbers here must agree
     with the constants in ccdp/tasks/bartender/scene.py (a test checks it). -->
<mujoco model="bartender">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.004" integrator="implicitfast" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <visual>
    <global offwidth="800" offheight="600"/>
    <quality shadowsize="2048"/>
    <headlight ambient=".3 .3 .3" diffuse=".35 .35 .35" specular=".05 .05 .05"/>
  </visual>
  <default>
    <geom contype="0" conaffinity="0"/>
  </default>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1=".55 .6 .7" rgb2=".12 .12 .16" width="256" height="256"/>
    <texture name="wood" type="2d" builtin="checker" rgb1=".45 .30 .18" rgb2=".42 .28 .17" width="256" height="256"/>
    <material name="table" texture="wood" texrepeat="4 4" specular=".2"/>
    <material name="glass" rgba=".8 .9 1 .25" specular=".9" shininess=".9"/>
    <material name="liquid" rgba=".85 .45 .05 .95" specular=".4"/>
    <material name="bottle" rgba=".10 .45 .20 .9" specular=".7" shininess=".8"/>
    <material name="metal" rgba=".7 .7 .72 1" specular=".8"/>
    <material name="arm" rgba=".2 .35 .8 1" specular=".4"/>
    <material name="tap" rgba=".25 .25 .28 1"/>
  </asset>
  <worldbody>
    <light name="key" directional="true" pos="0.3 -0.5 2" dir="0.1 0.3 -1" diffuse=".6 .6 .6" specular=".2 .2 .2" castshadow="true"/>
    <camera name="overview" pos="-0.35 -0.85 0.85" xyaxes="0.749 -0.662 0 0.365 0.413 0.834" fovy="45"/>
    <camera name="top" pos="0.3 0 1.6" xyaxes="1 0 0 0 1 0" fovy="45"/>

    <geom name="table" type="box" pos="0.3 0 -0.02" size="0.6 0.6 0.02" material="table"/>
    <!-- the serving position (rest pose) where the bottle is refilled: a tap above it -->
    <geom name="tap_post" type="cylinder" fromto="-0.12 0 0 -0.12 0 0.5" size="0.015" material="tap"/>
    <geom name="tap_arm" type="cylinder" fromto="-0.12 0 0.5 0 0 0.5" size="0.012" material="tap"/>
    <geom name="tap_spout" type="cylinder" fromto="0 0 0.5 0 0 0.46" size="0.008" material="metal"/>
    <geom name="puddle" type="cylinder" pos="0 0 0.0015" size="0.001 0.0015" rgba=".85 .45 .05 .9"/>

    <body name="cup0" pos="0.3 -0.2 0">
      <geom name="glass0" type="cylinder" pos="0 0 0.05" size="0.045 0.05" material="glass"/>
      <geom name="liquid0" type="cylinder" pos="0 0 0.006" size="0.039 0.001" rgba=".85 .45 .05 .95"/>
    </body>
    <body name="cup1" pos="0.4 0 0">
      <geom name="glass1" type="cylinder" pos="0 0 0.05" size="0.045 0.05" material="glass"/>
      <geom name="liquid1" type="cylinder" pos="0 0 0.006" size="0.039 0.001" rgba=".85 .45 .05 .95"/>
    </body>
    <body name="cup2" pos="0.5 0.2 0">
      <geom name="glass2" type="cylinder" pos="0 0 0.05" size="0.045 0.05" material="glass"/>
      <geom name="liquid2" type="cylinder" pos="0 0 0.006" size="0.039 0.001" rgba=".85 .45 .05 .95"/>
    </body>
    <body name="cup3" pos="0.6 -0.1 0">
      <geom name="glass3" type="cylinder" pos="0 0 0.05" size="0.045 0.05" material="glass"/>
      <geom name="liquid3" type="cylinder" pos="0 0 0.006" size="0.039 0.001" rgba=".85 .45 .05 .95"/>
    </body>

    <body name="hand" pos="0 0 0.36" gravcomp="1">
      <inertial pos="0 0 0.05" mass="1.0" diaginertia="0.005 0.005 0.005"/>
      <joint name="hand_x" type="slide" axis="1 0 0" range="-0.3 1.0" limited="true" damping="100"/>
      <joint name="hand_y" type="slide" axis="0 1 0" range="-0.6 0.6" limited="true" damping="100"/>
      <geom name="wrist" type="cylinder" fromto="0 -0.04 0.0 0 0.04 0.0" size="0.02" material="arm"/>
      <geom name="forearm" type="capsule" fromto="0 0 0.03 -0.1 -0.04 0.17" size="0.022" material="arm"/>
      <body name="bottle" gravcomp="1">
        <inertial pos="0 0 -0.12" mass="0.6" diaginertia="0.003 0.003 0.001"/>
        <joint name="tilt" type="hinge" axis="0 1 0" range="-0.2 2.6" limited="true" damping="0.75"/>
        <geom name="neck" type="cylinder" fromto="0 0 0 0 0 -0.07" size="0.012" material="bottle"/>
        <geom name="shoulder" type="cylinder" fromto="0 0 -0.07 0 0 -0.1" size="0.022" material="bottle"/>
        <geom name="body" type="cylinder" fromto="0 0 -0.1 0 0 -0.22" size="0.032" material="bottle"/>
        <geom name="collar" type="cylinder" fromto="0 0 0.004 0 0 -0.01" size="0.014" material="metal"/>
        <site name="mouth" pos="0 0 0" size="0.006" rgba="1 .2 .2 1"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="hand_x" joint="hand_x" kp="1500" ctrlrange="-0.3 1.0" ctrllimited="true"/>
    <position name="hand_y" joint="hand_y" kp="1500" ctrlrange="-0.6 0.6" ctrllimited="true"/>
    <position name="tilt" joint="tilt" kp="12" ctrlrange="-0.2 2.6" ctrllimited="true"/>
  </actuator>
</mujoco>
