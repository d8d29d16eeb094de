<!-- The legged robot's scene: a flat floor with friction, a marker for the light far on +x,
     rendering settings for headless video. Broken legs are applied with dm_control's PyMJCF
     (qdsega/tasks/legged/physics.py). -->
<mujoco model="legged12 scene">
  <include file="legged12.xml"/>

  <!-- the robot's size and where it stands: the viewer's free camera looks at center from
       1.5 x extent, and the clipping planes below scale with extent. Set by hand because the
       compiler's value spans the light marker 100 m ahead (101 m) -->
  <statistic center="0 0 0.05" extent="0.8"/>

  <visual>
    <!-- offscreen buffer for 640x480 video; the viewer opens looking at the robot's front
         left side from a little above -->
    <global offwidth="640" offheight="480" azimuth="-130" elevation="-20"/>
    <!-- shadows off: CPU rendering is ~4x faster without them -->
    <quality shadowsize="0"/>
    <!-- the headlight and the sun below share the lighting: lit faces stay below white -->
    <headlight ambient="0.3 0.3 0.3" diffuse="0.3 0.3 0.3" specular="0 0 0"/>
    <!-- near and far clipping planes in units of extent: 8 mm and 240 m (the light marker) -->
    <map znear="0.01" zfar="300"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.92 0.92 0.92" rgb2="0.82 0.82 0.82"
             width="512" height="512"/>
    <!-- 0.1 m squares: one square is a little more than the intact optimum's step -->
    <material name="grid" texture="grid" texrepeat="100 100"/>
  </asset>

  <worldbody>
    <!-- the sun, straight above: the scene's own light, beside the camera's headlight -->
    <light name="sun" pos="0 0 3" dir="0 0 -1" directional="true" diffuse="0.5 0.5 0.5"
           specular="0 0 0"/>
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
