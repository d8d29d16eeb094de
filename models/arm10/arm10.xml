<!-- The 10-link planar arm of the QDSEGA paper (section 3.1): the robot only.
     Units: metres, kilograms, seconds; angles in degrees where the compiler converts them
     (joint ranges), radians where it does not (actuator ctrlrange). See README.md. -->
<mujoco model="arm10">
  <compiler angle="degree" autolimits="true"/>

  <!-- 2 ms steps with implicitfast: the position actuators' damping (kv) is integrated
       implicitly, so the stiff, overdamped servos stay stable. -->
  <option timestep="0.002" integrator="implicitfast"/>

  <default>
    <default class="arm_joint">
      <!-- every joint turns about +z: the arm moves in the horizontal plane, so gravity
           (along -z) does no work and is carried by the joints. Range: the genes' -40..40 deg. -->
      <joint type="hinge" axis="0 0 1" range="-40 40" armature="0.01" damping="0"/>
    </default>
    <default class="arm_link">
      <!-- a capsule of 0.15 m along the link's x axis, radius 0.01 m (the minimal model's
           link_radius); 0.05 kg. Collides only with the obstacle (contype 1 / conaffinity 2
           against the obstacle's 2 / 1): links never collide with each other, as in the
           minimal model. solref 0.004 s (twice the time step): a stiff contact, so a servo
           pushing a light link into something does not sink it in (the default 0.02 s let
           a link pass through a wall). -->
      <geom type="capsule" fromto="0 0 0 0.15 0 0" size="0.01" mass="0.05"
            contype="1" conaffinity="2" solref="0.004 1" rgba="0.25 0.45 0.85 1"/>
    </default>
    <default class="arm_motor">
      <!-- the lower agents: position servos, kp [N m/rad], kv [N m s/rad]; see README.md for
           how the gains were chosen and measured. ctrlrange in radians (+-40 deg). -->
      <position kp="800" kv="30" ctrlrange="-0.6981317 0.6981317" forcerange="-40 40"/>
    </default>
  </default>

  <worldbody>
        <body name="link1" pos="0 0 0.05">
          <joint name="joint1" class="arm_joint"/>
          <geom name="link1" class="arm_link"/>
            <body name="link2" pos="0.15 0 0">
              <joint name="joint2" class="arm_joint"/>
              <geom name="link2" class="arm_link"/>
                <body name="link3" pos="0.15 0 0">
                  <joint name="joint3" class="arm_joint"/>
                  <geom name="link3" class="arm_link"/>
                    <body name="link4" pos="0.15 0 0">
                      <joint name="joint4" class="arm_joint"/>
                      <geom name="link4" class="arm_link"/>
                        <body name="link5" pos="0.15 0 0">
                          <joint name="joint5" class="arm_joint"/>
                          <geom name="link5" class="arm_link"/>
                            <body name="link6" pos="0.15 0 0">
                              <joint name="joint6" class="arm_joint"/>
                              <geom name="link6" class="arm_link"/>
                                <body name="link7" pos="0.15 0 0">
                                  <joint name="joint7" class="arm_joint"/>
                                  <geom name="link7" class="arm_link"/>
                                    <body name="link8" pos="0.15 0 0">
                                      <joint name="joint8" class="arm_joint"/>
                                      <geom name="link8" class="arm_link"/>
                                        <body name="link9" pos="0.15 0 0">
                                          <joint name="joint9" class="arm_joint"/>
                                          <geom name="link9" class="arm_link"/>
                                            <body name="link10" pos="0.15 0 0">
                                              <joint name="joint10" class="arm_joint"/>
                                              <geom name="link10" class="arm_link"/>
                                              <site name="tip" pos="0.15 0 0" size="0.012" rgba="0.9 0.2 0.2 1"/>
                                            </body>
                                        </body>
                                    </body>
                                </body>
                            </body>
                        </body>
                    </body>
                </body>
            </body>
        </body>
  </worldbody>

  <actuator>
    <position name="motor1" joint="joint1" class="arm_motor"/>
    <position name="motor2" joint="joint2" class="arm_motor"/>
    <position name="motor3" joint="joint3" class="arm_motor"/>
    <position name="motor4" joint="joint4" class="arm_motor"/>
    <position name="motor5" joint="joint5" class="arm_motor"/>
    <position name="motor6" joint="joint6" class="arm_motor"/>
    <position name="motor7" joint="joint7" class="arm_motor"/>
    <position name="motor8" joint="joint8" class="arm_motor"/>
    <position name="motor9" joint="joint9" class="arm_motor"/>
    <position name="motor10" joint="joint10" class="arm_motor"/>
  </actuator>

  <sensor>
    <!-- read by the lower agents: the tip, and each servo's force (saturation) -->
    <framepos name="tip_pos" objtype="site" objname="tip"/>
    <actuatorfrc name="force1" actuator="motor1"/>
    <actuatorfrc name="force2" actuator="motor2"/>
    <actuatorfrc name="force3" actuator="motor3"/>
    <actuatorfrc name="force4" actuator="motor4"/>
    <actuatorfrc name="force5" actuator="motor5"/>
    <actuatorfrc name="force6" actuator="motor6"/>
    <actuatorfrc name="force7" actuator="motor7"/>
    <actuatorfrc name="force8" actuator="motor8"/>
    <actuatorfrc name="force9" actuator="motor9"/>
    <actuatorfrc name="force10" actuator="motor10"/>
  </sensor>

  <keyframe>
    <key name="home" qpos="0 0 0 0 0 0 0 0 0 0" ctrl="0 0 0 0 0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
