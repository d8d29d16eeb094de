<!-- The arm's scene: floor, the obstacle (a mocap body moved along its orbit by the code),
     the goal (a site), a camera from above, and rendering settings for headless video.
     Environment changes (goal, orbit) are applied with dm_control's PyMJCF. -->
<mujoco model="arm10 scene">
  <include file="arm10.xml"/>

  <!-- the orbit of the obstacle: centre x, centre y, radius [m] (paper 3.1.1) -->
  <custom>
    <numeric name="orbit" data="0.5 0.5 0.3"/>
  </custom>

  <!-- the workspace: the viewer's free camera looks at center from 1.5 x extent, and the
       clipping planes scale with extent. Centre: halfway along the straight arm (base at the
       origin, 1.5 m long along +x), and between it and the goal and orbit near (0.5, 0.5);
       extent: the arm's length, so the free camera sees the whole arm -->
  <statistic center="0.75 0.25 0.05" extent="1.5"/>

  <visual>
    <!-- offscreen buffer for 640x480 video; the viewer opens looking down at the arm's
         plane from 60 deg above it -->
    <global offwidth="640" offheight="480" azimuth="-90" elevation="-60"/>
    <!-- shadows off: CPU (llvmpipe) rendering is ~4x faster without them and a top view
         needs none -->
    <quality shadowsize="0"/>
    <!-- the headlight and the sun below share the lighting: lit faces stay below white -->
    <headlight ambient="0.3 0.3 0.3" diffuse="0.3 0.3 0.3" specular="0 0 0"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.92 0.92 0.92" rgb2="0.85 0.85 0.85"
             width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="8 8"/>
  </asset>

  <worldbody>
    <!-- the sun, straight above: the scene's own light, beside the camera's headlight -->
    <light name="sun" pos="0.5 0.3 3" dir="0 0 -1" directional="true" diffuse="0.5 0.5 0.5"
           specular="0 0 0"/>
    <!-- visual only: the arm works 5 cm above it and never touches it -->
    <geom name="floor" type="plane" size="2 2 0.01" pos="0.4 0.3 0" material="grid"
          contype="0" conaffinity="0"/>
    <!-- a sphere of radius 0.1 m centred in the arm's plane: in that plane it is the paper's
         circular obstacle. contype 2 / conaffinity 1: it touches the links only. -->
    <body name="obstacle" mocap="true" pos="0.8 0.5 0.05">
      <geom name="obstacle" type="sphere" size="0.1" contype="2" conaffinity="1" solref="0.004 1"
            rgba="0.85 0.3 0.2 0.8"/>
    </body>
    <!-- the goal: a flat disk of radius 0.1 m (paper), visual only -->
    <site name="goal" type="cylinder" pos="0.5 0.5 0.05" size="0.1 0.002" rgba="0.2 0.8 0.3 0.5"/>
    <camera name="top" pos="0.45 0.35 2.6" xyaxes="1 0 0 0 1 0" fovy="45"/>
  </worldbody>
</mujoco>
