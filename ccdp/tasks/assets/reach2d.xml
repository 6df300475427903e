<!-- reach2d: the paper's Fig. 3 illustration. A planar point robot (two slide
     joints with position actuators) and four goal sites; a blocked goal has a
     lid (a mocap box) that the robot collides with, so it cannot reach it. -->
<mujoco model="reach2d">
  <option timestep="0.01" gravity="0 0 0"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1=".92 .92 .92" rgb2=".85 .85 .85" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="4 4"/>
  </asset>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1"/>
    <camera name="top" pos="0 0 3.2" xyaxes="1 0 0 0 1 0"/>
    <geom name="floor" type="plane" size="1.2 1.2 0.01" material="grid" contype="0" conaffinity="0"/>
    <body name="robot" pos="0 0 0.05">
      <joint name="x" type="slide" axis="1 0 0" damping="6" range="-1.1 1.1" limited="true"/>
      <joint name="y" type="slide" axis="0 1 0" damping="6" range="-1.1 1.1" limited="true"/>
      <geom name="robot" type="sphere" size="0.05" rgba=".1 .3 .9 1" contype="1" conaffinity="1" density="1000"/>
    </body>
    <site name="goal0" pos=" 0.65  0.65 0.05" size="0.08" rgba=".1 .8 .2 .5"/>
    <site name="goal1" pos="-0.65  0.65 0.05" size="0.08" rgba=".1 .8 .2 .5"/>
    <site name="goal2" pos="-0.65 -0.65 0.05" size="0.08" rgba=".1 .8 .2 .5"/>
    <site name="goal3" pos=" 0.65 -0.65 0.05" size="0.08" rgba=".1 .8 .2 .5"/>
    <body name="lid0" mocap="true" pos="3 3 0.05"><geom type="box" size="0.16 0.16 0.06" rgba=".8 .1 .1 .8" contype="1" conaffinity="1"/></body>
    <body name="lid1" mocap="true" pos="3 3 0.05"><geom type="box" size="0.16 0.16 0.06" rgba=".8 .1 .1 .8" contype="1" conaffinity="1"/></body>
    <body name="lid2" mocap="true" pos="3 3 0.05"><geom type="box" size="0.16 0.16 0.06" rgba=".8 .1 .1 .8" contype="1" conaffinity="1"/></body>
    <body name="lid3" mocap="true" pos="3 3 0.05"><geom type="box" size="0.16 0.16 0.06" rgba=".8 .1 .1 .8" contype="1" conaffinity="1"/></body>
  </worldbody>
  <actuator>
    <position name="ax" joint="x" kp="20" ctrlrange="-1.1 1.1"/>
    <position name="ay" joint="y" kp="20" ctrlrange="-1.1 1.1"/>
  </actuator>
</mujoco>
