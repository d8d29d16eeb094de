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
      <!-- a link: a capsule of 0.15 m along the link's x axis, radius 0.01 m (the minimal
           model's link_radius; the code sets this class's size from ArmConfig.link_radius, and
           both geoms of a link inherit it). Each link has two geoms: one drawn (group 2,
           which renderers show by default), one that collides (group 3, hidden by default). -->
      <geom type="capsule" fromto="0 0 0 0.15 0 0" size="0.01" rgba="0.25 0.45 0.85 1"/>
      <default class="visual">
        <!-- no contacts, no mass: the collision geom carries the link's -->
        <geom contype="0" conaffinity="0" group="2" mass="0"/>
      </default>
      <default class="collision">
        <!-- 0.05 kg. Collides only with the obstacle (contype 1 / conaffinity 2 against the
             obstacle's 2 / 1): links never collide with each other, as in the minimal model.
             solref 0.004 s (twice the time step): a stiff contact, so a servo pushing a light
             link into something does not sink it in (the default 0.02 s let a link pass
             through a wall). -->
        <geom group="3" mass="0.05" contype="1" conaffinity="2" solref="0.004 1"/>
      </default>
    </default>
    <default class="arm_motor">
      <!-- the lower agents: position servos, kp [N m/rad], kv [N m s/rad], forcerange [N m];
           see README.md for how the gains were chosen and measured. ctrlrange: +-40 deg (the
           joint's range) written in radians to 7 digits, 8e-10 rad inside the range: a target
           at the joint's limit (a gene of +-40 deg) is clamped to it. Every result in README
           was simulated with this clamp; inheritrange="1" would give the exact range and
           move those moves' setpoints by 8e-10 rad, so it stays until they are rerun. -->
      <position kp="800" kv="30" ctrlrange="-0.6981317 0.6981317" forcerange="-40 40"/>
    </default>
  </default>

  <worldbody>
        <body name="link1" pos="0 0 0.05">
          <joint name="joint1" class="arm_joint"/>
          <geom name="link1_visual" class="visual"/>
          <geom name="link1" class="collision"/>
            <body name="link2" pos="0.15 0 0">
              <joint name="joint2" class="arm_joint"/>
              <geom name="link2_visual" class="visual"/>
              <geom name="link2" class="collision"/>
                <body name="link3" pos="0.15 0 0">
                  <joint name="joint3" class="arm_joint"/>
                  <geom name="link3_visual" class="visual"/>
                  <geom name="link3" class="collision"/>
                    <body name="link4" pos="0.15 0 0">
                      <joint name="joint4" class="arm_joint"/>
                      <geom name="link4_visual" class="visual"/>
                      <geom name="link4" class="collision"/>
                        <body name="link5" pos="0.15 0 0">
                          <joint name="joint5" class="arm_joint"/>
                          <geom name="link5_visual" class="visual"/>
                          <geom name="link5" class="collision"/>
                            <body name="link6" pos="0.15 0 0">
                              <joint name="joint6" class="arm_joint"/>
                              <geom name="link6_visual" class="visual"/>
                              <geom name="link6" class="collision"/>
                                <body name="link7" pos="0.15 0 0">
                                  <joint name="joint7" class="arm_joint"/>
                                  <geom name="link7_visual" class="visual"/>
                                  <geom name="link7" class="collision"/>
                                    <body name="link8" pos="0.15 0 0">
                                      <joint name="joint8" class="arm_joint"/>
                                      <geom name="link8_visual" class="visual"/>
                                      <geom name="link8" class="collision"/>
                                        <body name="link9" pos="0.15 0 0">
                                          <joint name="joint9" class="arm_joint"/>
                                          <geom name="link9_visual" class="visual"/>
                                          <geom name="link9" class="collision"/>
                                            <body name="link10" pos="0.15 0 0">
                                              <joint name="joint10" class="arm_joint"/>
                                              <geom name="link10_visual" class="visual"/>
                                              <geom name="link10" class="collision"/>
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
    <!-- the tip's position, and each servo's force (the lower agents read it: saturation) -->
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
    <!-- home: the arm straight along +x, every servo holding 0 (the paper's initial state) -->
    <key name="home" qpos="0 0 0 0 0 0 0 0 0 0" ctrl="0 0 0 0 0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
