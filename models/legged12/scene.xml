<!-- The legged robot's scene: a flat floor with friction, a marker for the light far on +x,
     rendering settings for headless video. Broken legs are applied with dm_control's PyMJCF
     (qdsega/tasks/legged/physics.py). -->
<mujoco model="legged12 scene">
  <include file="legged12.xml"/>

  <visual>
    <!-- offscreen buffer for 640x480 video; shadows off (CPU rendering ~4x faster) -->
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="0"/>
    <headlight ambient="0.5 0.5 0.5" diffuse="0.5 0.5 0.5"/>
    <map znear="0.01" zfar="300"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.92 0.92 0.92" rgb2="0.82 0.82 0.82"
             width="512" height="512"/>
    <!-- 0.1 m squares: one square is a little more than the intact optimum's step -->
    <material name="grid" texture="grid" texrepeat="100 100"/>
  </asset>

  <worldbody>
    <!-- 20 x 20 m floor; contype 0 / conaffinity 3 meets the feet (1) and the torso (2).
         friction 1.0 (sliding; the feet's own is 1.0 too: MuJoCo takes the larger) -->
    <geom name="floor" type="plane" size="10 10 0.05" material="grid" contype="0"
          conaffinity="3" friction="1.0 0.005 0.0001"/>
    <!-- the light, 100 m ahead on +x (LeggedConfig.light_distance): visual only -->
    <site name="light" type="sphere" pos="100 0 1" size="1" rgba="1 0.9 0.2 1"/>
    <!-- a line toward the light, visual only: straight walking follows it -->
    <site name="heading" type="box" pos="5 0 0.0005" size="5 0.003 0.0005"
          rgba="0.9 0.7 0.1 1"/>
  </worldbody>
</mujoco>
