<!-- object_packing (OP): twelve cubes on a table and three baskets of capacity 4.

     Units: metres, kilograms, seconds. The table's top surface is z = 0; the
     robot's base (the distance reference of "the nearest basket") is the world
     origin, beside the table's near edge.

     basket_0..2  static open boxes at (0, 0.4), (0.4, 0.52), (0.8, 0.64): at
                  increasing distances from the robot (0.400, 0.660, 1.029 m). Interior 0.07 x 0.07 (half-width
                  0.035), floor top at z = 0.01, rim (wall tops) at z = 0.22:
                  the 0.21 m shaft holds exactly four stacked 0.05 m cubes (the
                  fourth one's top at 0.21, 1 cm below the rim); a fifth one
                  rests on the stack with its centre at 0.235, above the rim.
     obj_0..11    free cubes (half-size 0.025, 0.1 kg). The task switches their
                  collisions (geom and body contype / conaffinity) and their gravity
                  compensation (body_gravcomp) per scene: an object waiting on
                  the table is a non-colliding ghost held by gravcomp = 1 (it
                  costs no contacts); the carried object and the packed ones
                  collide and fall under gravity.
     gripper      a mocap body (visual only) drawn around the carried cube.

     Sleeping islands are enabled: settled stacks stop costing contacts and
     wake when a falling cube touches them; the task takes the released cube's
     island falling asleep as "settled".

     Numbers here must agree with the constants in object_packing.py (a test
     checks it). -->
<mujoco model="object_packing">
  <compiler angle="radian"/>
  <option timestep="0.002" integrator="implicitfast" gravity="0 0 -9.81">
    <flag sleep="enable"/>
  </option>
  <visual>
    <global offwidth="800" offheight="600"/>
    <quality shadowsize="2048"/>
    <headlight ambient=".3 .3 .3" diffuse=".3 .3 .3" specular=".05 .05 .05"/>
  </visual>
  <default>
    <geom solref="0.01 1" solimp="0.95 0.99 0.001" friction="0.6 0.005 0.0001"/>
    <default class="basket">
      <geom type="box" material="basket" contype="1" conaffinity="1"/>
    </default>
    <default class="object">
      <geom type="box" size="0.025 0.025 0.025" mass="0.1" contype="0" conaffinity="0"/>
    </default>
    <default class="hand">
      <geom type="box" material="hand" contype="0" conaffinity="0"/>
    </default>
  </default>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1=".6 .7 .82" rgb2=".12 .14 .18" width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" rgb1=".82 .74 .62" rgb2=".78 .70 .58" width="256" height="256"/>
    <material name="table" texture="grid" texrepeat="8 8" specular=".1"/>
    <material name="area" rgba=".92 .90 .84 1"/>
    <material name="basket" rgba=".30 .42 .55 .45" specular=".3"/>
    <material name="hand" rgba=".20 .45 .90 1" specular=".4"/>
    <material name="robot" rgba=".35 .35 .38 1" specular=".4"/>
  </asset>
  <worldbody>
    <light name="key" directional="true" pos="0.3 -0.5 2" dir="-0.2 0.3 -1" diffuse=".55 .55 .55" specular=".2 .2 .2" castshadow="true"/>
    <camera name="overview" pos="-0.35 -0.8 0.95" xyaxes="0.791 -0.611 0 0.377 0.488 0.788" fovy="50"/>
    <camera name="top" pos="0.3 0.05 1.6" xyaxes="1 0 0 0 1 0" fovy="50"/>

    <geom name="table" type="box" pos="0.4 0.175 -0.02" size="0.6 0.575 0.02" material="table" contype="1" conaffinity="1"/>
    <!-- where the objects wait (visual only) -->
    <geom name="area" type="box" pos="0.425 0 0.0002" size="0.35 0.175 0.0002" material="area" contype="0" conaffinity="0"/>
    <!-- the robot's base (visual only): the origin of the basket distances -->
    <geom name="robot_base" type="cylinder" pos="0 0 0.03" size="0.05 0.03" material="robot" contype="0" conaffinity="0"/>
    <body name="basket_0" pos="0 0.4 0">
      <geom name="basket_0_floor" class="basket" pos="0 0 0.005" size="0.043000000000000003 0.043000000000000003 0.005"/>
      <geom name="basket_0_wall_xp" class="basket" pos="0.03900000000000001 0 0.11" size="0.004 0.043000000000000003 0.11"/>
      <geom name="basket_0_wall_xm" class="basket" pos="-0.03900000000000001 0 0.11" size="0.004 0.043000000000000003 0.11"/>
      <geom name="basket_0_wall_yp" class="basket" pos="0 0.03900000000000001 0.11" size="0.035 0.004 0.11"/>
      <geom name="basket_0_wall_ym" class="basket" pos="0 -0.03900000000000001 0.11" size="0.035 0.004 0.11"/>
    </body>
    <body name="basket_1" pos="0.4 0.52 0">
      <geom name="basket_1_floor" class="basket" pos="0 0 0.005" size="0.043000000000000003 0.043000000000000003 0.005"/>
      <geom name="basket_1_wall_xp" class="basket" pos="0.03900000000000001 0 0.11" size="0.004 0.043000000000000003 0.11"/>
      <geom name="basket_1_wall_xm" class="basket" pos="-0.03900000000000001 0 0.11" size="0.004 0.043000000000000003 0.11"/>
      <geom name="basket_1_wall_yp" class="basket" pos="0 0.03900000000000001 0.11" size="0.035 0.004 0.11"/>
      <geom name="basket_1_wall_ym" class="basket" pos="0 -0.03900000000000001 0.11" size="0.035 0.004 0.11"/>
    </body>
    <body name="basket_2" pos="0.8 0.64 0">
      <geom name="basket_2_floor" class="basket" pos="0 0 0.005" size="0.043000000000000003 0.043000000000000003 0.005"/>
      <geom name="basket_2_wall_xp" class="basket" pos="0.03900000000000001 0 0.11" size="0.004 0.043000000000000003 0.11"/>
      <geom name="basket_2_wall_xm" class="basket" pos="-0.03900000000000001 0 0.11" size="0.004 0.043000000000000003 0.11"/>
      <geom name="basket_2_wall_yp" class="basket" pos="0 0.03900000000000001 0.11" size="0.035 0.004 0.11"/>
      <geom name="basket_2_wall_ym" class="basket" pos="0 -0.03900000000000001 0.11" size="0.035 0.004 0.11"/>
    </body>
    <body name="obj_0" pos="-1.00 1.5 0.025" gravcomp="1">
      <freejoint name="obj_0"/>
      <geom name="obj_0" class="object" rgba="0.90 0.23 0.23 1"/>
    </body>
    <body name="obj_1" pos="-1.10 1.5 0.025" gravcomp="1">
      <freejoint name="obj_1"/>
      <geom name="obj_1" class="object" rgba="0.90 0.56 0.23 1"/>
    </body>
    <body name="obj_2" pos="-1.20 1.5 0.025" gravcomp="1">
      <freejoint name="obj_2"/>
      <geom name="obj_2" class="object" rgba="0.90 0.90 0.23 1"/>
    </body>
    <body name="obj_3" pos="-1.30 1.5 0.025" gravcomp="1">
      <freejoint name="obj_3"/>
      <geom name="obj_3" class="object" rgba="0.56 0.90 0.23 1"/>
    </body>
    <body name="obj_4" pos="-1.40 1.5 0.025" gravcomp="1">
      <freejoint name="obj_4"/>
      <geom name="obj_4" class="object" rgba="0.23 0.90 0.23 1"/>
    </body>
    <body name="obj_5" pos="-1.50 1.5 0.025" gravcomp="1">
      <freejoint name="obj_5"/>
      <geom name="obj_5" class="object" rgba="0.23 0.90 0.56 1"/>
    </body>
    <body name="obj_6" pos="-1.60 1.5 0.025" gravcomp="1">
      <freejoint name="obj_6"/>
      <geom name="obj_6" class="object" rgba="0.23 0.90 0.90 1"/>
    </body>
    <body name="obj_7" pos="-1.70 1.5 0.025" gravcomp="1">
      <freejoint name="obj_7"/>
      <geom name="obj_7" class="object" rgba="0.23 0.56 0.90 1"/>
    </body>
    <body name="obj_8" pos="-1.80 1.5 0.025" gravcomp="1">
      <freejoint name="obj_8"/>
      <geom name="obj_8" class="object" rgba="0.23 0.23 0.90 1"/>
    </body>
    <body name="obj_9" pos="-1.90 1.5 0.025" gravcomp="1">
      <freejoint name="obj_9"/>
      <geom name="obj_9" class="object" rgba="0.56 0.23 0.90 1"/>
    </body>
    <body name="obj_10" pos="-2.00 1.5 0.025" gravcomp="1">
      <freejoint name="obj_10"/>
      <geom name="obj_10" class="object" rgba="0.90 0.23 0.90 1"/>
    </body>
    <body name="obj_11" pos="-2.10 1.5 0.025" gravcomp="1">
      <freejoint name="obj_11"/>
      <geom name="obj_11" class="object" rgba="0.90 0.23 0.56 1"/>
    </body>
    <body name="gripper" mocap="true" pos="0 0 0.4">
      <geom name="palm" class="hand" pos="0 0 0.04" size="0.045 0.012 0.01"/>
      <geom name="finger_left" class="hand" pos="-0.035 0 0.01" size="0.006 0.012 0.03"/>
      <geom name="finger_right" class="hand" pos="0.035 0 0.01" size="0.006 0.012 0.03"/>
      <geom name="wrist" type="cylinder" pos="0 0 0.15" size="0.015 0.1" material="robot" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
</mujoco>
