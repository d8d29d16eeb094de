<!-- The 12-legged robot of the QDSEGA paper (section 3.2): the robot only.
     Legs are numbered 1-12, odd on the left (+y), even on the right, front (+x) to back;
     each has a swing hinge (about the torso's z: foot forward/back) and a lift hinge
     (about the leg's x: foot up/down) driven by MuJoCo position servos, the lower agents.
     Units: metres, kilograms, seconds, newtons; angles in degrees where the compiler
     converts them (joint ranges), radians where it does not (ctrlrange). See README.md. -->
<mujoco model="legged12">
  <compiler angle="degree" autolimits="true"/>

  <!-- 4 ms steps: the feet's contacts (solref 0.01 s) still span 2.5 steps, and the servos'
       damping (kv) is integrated implicitly (implicitfast); 2 ms gave the same gaits within
       3 % (README) at twice the cost.
       Elliptic friction cones: the default pyramidal cone has its four edges along the
       floor's x and y axes, so friction, and with it a step, depends on the robot's
       heading. The same step from the same stance turned 5 deg went from a COM outside
       the feet for 3 physics steps to 12 (a tumble), and cached steps (all simulated
       heading +x) disagreed with continuous walks that had turned (issue 12). With this
       cone a step is the same at any heading to 1e-12 (tested). -->
  <option timestep="0.004" integrator="implicitfast" cone="elliptic"/>

  <default>
    <default class="swing_left">
      <!-- +-17.46 deg of swing puts the foot 0.03 m (the minimal model's swing) ahead of or
           behind its hip; positive swing moves the foot forward on either side, hence the
           mirrored axes. The range leaves room for overshoot. -->
      <joint type="hinge" axis="0 0 -1" range="-30 30" armature="0.002" damping="0.05"/>
    </default>
    <default class="swing_right">
      <joint type="hinge" axis="0 0 1" range="-30 30" armature="0.002" damping="0.05"/>
    </default>
    <default class="lift_left">
      <!-- positive lift raises the foot on either side, hence the mirrored axes -->
      <joint type="hinge" axis="1 0 0" range="-10 70" armature="0.002" damping="0.05"/>
    </default>
    <default class="lift_right">
      <joint type="hinge" axis="-1 0 0" range="-10 70" armature="0.002" damping="0.05"/>
    </default>
    <!-- Geoms are either visual (drawn: group 2, which renderers show by default; never
         collide) or collision (group 3, hidden by default; touch the floor). The legs never
         collide with each other or the torso, as in the minimal model, so thigh, shank and
         hip are visual only and carry their links' mass; a collision geom that must also be
         seen (torso, feet) has a massless visual twin named <name>_visual. -->
    <default class="visual">
      <geom contype="0" conaffinity="0" group="2"/>
      <default class="hip">
        <!-- the hinge housing: it carries the hip body's mass -->
        <geom type="sphere" size="0.012" mass="0.01" rgba="0.3 0.3 0.35 1"/>
      </default>
      <default class="leg_visual">
        <!-- thigh 0.10 m outward, shank 0.08 m down: capsules of radius 6 mm, 0.04 kg each -->
        <geom type="capsule" size="0.006" mass="0.04" rgba="0.25 0.45 0.85 1"/>
        <default class="thigh_left"><geom fromto="0 0 0 0 0.1 0"/></default>
        <default class="thigh_right"><geom fromto="0 0 0 0 -0.1 0"/></default>
        <default class="shank_left"><geom fromto="0 0.1 0 0 0.1 -0.08"/></default>
        <default class="shank_right"><geom fromto="0 -0.1 0 0 -0.1 -0.08"/></default>
      </default>
      <default class="foot_visual">
        <!-- the foot as drawn: the collision sphere's shape, no mass (the collision foot has it) -->
        <geom type="sphere" size="0.012" mass="0" rgba="0.15 0.15 0.15 1"/>
      </default>
    </default>
    <default class="collision">
      <geom group="3"/>
      <default class="foot">
        <!-- a sphere: its contact with the flat floor lies right below its centre, so the
             support polygon is the hull of the loaded feet's centres projected on the floor.
             contype 1 / conaffinity 0 against the floor's 0 / 1: feet touch the floor only.
             friction 1.0 so a pushing foot does not slip; solref 0.01 s (2.5 time steps) keeps
             the stance stiff without ringing. -->
        <geom type="sphere" size="0.012" mass="0.02" contype="1" conaffinity="0" condim="3"
              friction="1.0 0.005 0.0001" solref="0.01 1" rgba="0.15 0.15 0.15 1"/>
      </default>
    </default>
    <default class="foot_site">
      <!-- the touch sensor counts contacts inside this site: a little larger than the foot -->
      <site type="sphere" size="0.016" rgba="0 0 0 0"/>
    </default>
    <!-- servos: kp [N m/rad], kv [N m s/rad], forcerange [N m]: see README.md. Their control
         range is their joint's range (inheritrange="1"), which the compiler converts to radians. -->
    <default class="swing_servo">
      <position kp="30" kv="1" inheritrange="1" forcerange="-4 4"/>
    </default>
    <default class="lift_servo">
      <!-- holds the body: a foot carrying 10 N needs 1 N m, which sags kp 60 by 0.95 deg
           (1.7 mm at the foot); measured 0.07 deg per N standing (README) -->
      <position kp="60" kv="1.5" inheritrange="1" forcerange="-6 6"/>
    </default>
  </default>

  <worldbody>
    <!-- the torso: 0.60 x 0.12 x 0.03 m, 2 kg; its centre at the hips' height, 0.092 m (the
         shank 0.08 + the foot radius 0.012). It collides with the floor (contype 2) so that a
         fall onto it is seen; the torso site (a little larger) holds its touch sensor. -->
    <body name="torso" pos="0 0 0.092">
      <freejoint name="root"/>
      <geom name="torso_visual" class="visual" type="box" size="0.30 0.06 0.015" mass="0"
            rgba="0.8 0.6 0.2 1"/>
      <geom name="torso" class="collision" type="box" size="0.30 0.06 0.015" mass="2.0"
            contype="2" conaffinity="0" rgba="0.8 0.6 0.2 1"/>
      <site name="torso" type="box" size="0.305 0.065 0.02" rgba="0 0 0 0"/>
      <!-- faces forward (+x): the light -->
      <geom name="nose" class="visual" type="sphere" pos="0.30 0 0.015" size="0.015" mass="0"
            rgba="0.9 0.2 0.2 1"/>
      <camera name="track" mode="trackcom" pos="-0.9 -1.2 0.9" xyaxes="0.8 -0.6 0 0.3 0.4 0.866"/>
      <!-- leg 1: left, pair 1 from the front -->
      <body name="hip1" pos="0.25 0.0546 0">
        <joint name="swing1" class="swing_left"/>
        <geom name="hip1" class="hip"/>
        <body name="thigh1">
          <joint name="lift1" class="lift_left"/>
          <geom name="thigh1" class="thigh_left"/>
          <geom name="shank1" class="shank_left"/>
          <geom name="foot1_visual" class="foot_visual" pos="0 0.1 -0.08"/>
          <geom name="foot1" class="foot" pos="0 0.1 -0.08"/>
          <site name="foot1" class="foot_site" pos="0 0.1 -0.08"/>
        </body>
      </body>
      <!-- leg 2: right, pair 1 from the front -->
      <body name="hip2" pos="0.25 -0.0546 0">
        <joint name="swing2" class="swing_right"/>
        <geom name="hip2" class="hip"/>
        <body name="thigh2">
          <joint name="lift2" class="lift_right"/>
          <geom name="thigh2" class="thigh_right"/>
          <geom name="shank2" class="shank_right"/>
          <geom name="foot2_visual" class="foot_visual" pos="0 -0.1 -0.08"/>
          <geom name="foot2" class="foot" pos="0 -0.1 -0.08"/>
          <site name="foot2" class="foot_site" pos="0 -0.1 -0.08"/>
        </body>
      </body>
      <!-- leg 3: left, pair 2 from the front -->
      <body name="hip3" pos="0.15 0.0546 0">
        <joint name="swing3" class="swing_left"/>
        <geom name="hip3" class="hip"/>
        <body name="thigh3">
          <joint name="lift3" class="lift_left"/>
          <geom name="thigh3" class="thigh_left"/>
          <geom name="shank3" class="shank_left"/>
          <geom name="foot3_visual" class="foot_visual" pos="0 0.1 -0.08"/>
          <geom name="foot3" class="foot" pos="0 0.1 -0.08"/>
          <site name="foot3" class="foot_site" pos="0 0.1 -0.08"/>
        </body>
      </body>
      <!-- leg 4: right, pair 2 from the front -->
      <body name="hip4" pos="0.15 -0.0546 0">
        <joint name="swing4" class="swing_right"/>
        <geom name="hip4" class="hip"/>
        <body name="thigh4">
          <joint name="lift4" class="lift_right"/>
          <geom name="thigh4" class="thigh_right"/>
          <geom name="shank4" class="shank_right"/>
          <geom name="foot4_visual" class="foot_visual" pos="0 -0.1 -0.08"/>
          <geom name="foot4" class="foot" pos="0 -0.1 -0.08"/>
          <site name="foot4" class="foot_site" pos="0 -0.1 -0.08"/>
        </body>
      </body>
      <!-- leg 5: left, pair 3 from the front -->
      <body name="hip5" pos="0.05 0.0546 0">
        <joint name="swing5" class="swing_left"/>
        <geom name="hip5" class="hip"/>
        <body name="thigh5">
          <joint name="lift5" class="lift_left"/>
          <geom name="thigh5" class="thigh_left"/>
          <geom name="shank5" class="shank_left"/>
          <geom name="foot5_visual" class="foot_visual" pos="0 0.1 -0.08"/>
          <geom name="foot5" class="foot" pos="0 0.1 -0.08"/>
          <site name="foot5" class="foot_site" pos="0 0.1 -0.08"/>
        </body>
      </body>
      <!-- leg 6: right, pair 3 from the front -->
      <body name="hip6" pos="0.05 -0.0546 0">
        <joint name="swing6" class="swing_right"/>
        <geom name="hip6" class="hip"/>
        <body name="thigh6">
          <joint name="lift6" class="lift_right"/>
          <geom name="thigh6" class="thigh_right"/>
          <geom name="shank6" class="shank_right"/>
          <geom name="foot6_visual" class="foot_visual" pos="0 -0.1 -0.08"/>
          <geom name="foot6" class="foot" pos="0 -0.1 -0.08"/>
          <site name="foot6" class="foot_site" pos="0 -0.1 -0.08"/>
        </body>
      </body>
      <!-- leg 7: left, pair 4 from the front -->
      <body name="hip7" pos="-0.05 0.0546 0">
        <joint name="swing7" class="swing_left"/>
        <geom name="hip7" class="hip"/>
        <body name="thigh7">
          <joint name="lift7" class="lift_left"/>
          <geom name="thigh7" class="thigh_left"/>
          <geom name="shank7" class="shank_left"/>
          <geom name="foot7_visual" class="foot_visual" pos="0 0.1 -0.08"/>
          <geom name="foot7" class="foot" pos="0 0.1 -0.08"/>
          <site name="foot7" class="foot_site" pos="0 0.1 -0.08"/>
        </body>
      </body>
      <!-- leg 8: right, pair 4 from the front -->
      <body name="hip8" pos="-0.05 -0.0546 0">
        <joint name="swing8" class="swing_right"/>
        <geom name="hip8" class="hip"/>
        <body name="thigh8">
          <joint name="lift8" class="lift_right"/>
          <geom name="thigh8" class="thigh_right"/>
          <geom name="shank8" class="shank_right"/>
          <geom name="foot8_visual" class="foot_visual" pos="0 -0.1 -0.08"/>
          <geom name="foot8" class="foot" pos="0 -0.1 -0.08"/>
          <site name="foot8" class="foot_site" pos="0 -0.1 -0.08"/>
        </body>
      </body>
      <!-- leg 9: left, pair 5 from the front -->
      <body name="hip9" pos="-0.15 0.0546 0">
        <joint name="swing9" class="swing_left"/>
        <geom name="hip9" class="hip"/>
        <body name="thigh9">
          <joint name="lift9" class="lift_left"/>
          <geom name="thigh9" class="thigh_left"/>
          <geom name="shank9" class="shank_left"/>
          <geom name="foot9_visual" class="foot_visual" pos="0 0.1 -0.08"/>
          <geom name="foot9" class="foot" pos="0 0.1 -0.08"/>
          <site name="foot9" class="foot_site" pos="0 0.1 -0.08"/>
        </body>
      </body>
      <!-- leg 10: right, pair 5 from the front -->
      <body name="hip10" pos="-0.15 -0.0546 0">
        <joint name="swing10" class="swing_right"/>
        <geom name="hip10" class="hip"/>
        <body name="thigh10">
          <joint name="lift10" class="lift_right"/>
          <geom name="thigh10" class="thigh_right"/>
          <geom name="shank10" class="shank_right"/>
          <geom name="foot10_visual" class="foot_visual" pos="0 -0.1 -0.08"/>
          <geom name="foot10" class="foot" pos="0 -0.1 -0.08"/>
          <site name="foot10" class="foot_site" pos="0 -0.1 -0.08"/>
        </body>
      </body>
      <!-- leg 11: left, pair 6 from the front -->
      <body name="hip11" pos="-0.25 0.0546 0">
        <joint name="swing11" class="swing_left"/>
        <geom name="hip11" class="hip"/>
        <body name="thigh11">
          <joint name="lift11" class="lift_left"/>
          <geom name="thigh11" class="thigh_left"/>
          <geom name="shank11" class="shank_left"/>
          <geom name="foot11_visual" class="foot_visual" pos="0 0.1 -0.08"/>
          <geom name="foot11" class="foot" pos="0 0.1 -0.08"/>
          <site name="foot11" class="foot_site" pos="0 0.1 -0.08"/>
        </body>
      </body>
      <!-- leg 12: right, pair 6 from the front -->
      <body name="hip12" pos="-0.25 -0.0546 0">
        <joint name="swing12" class="swing_right"/>
        <geom name="hip12" class="hip"/>
        <body name="thigh12">
          <joint name="lift12" class="lift_right"/>
          <geom name="thigh12" class="thigh_right"/>
          <geom name="shank12" class="shank_right"/>
          <geom name="foot12_visual" class="foot_visual" pos="0 -0.1 -0.08"/>
          <geom name="foot12" class="foot" pos="0 -0.1 -0.08"/>
          <site name="foot12" class="foot_site" pos="0 -0.1 -0.08"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="swing1" joint="swing1" class="swing_servo"/>
    <position name="lift1" joint="lift1" class="lift_servo"/>
    <position name="swing2" joint="swing2" class="swing_servo"/>
    <position name="lift2" joint="lift2" class="lift_servo"/>
    <position name="swing3" joint="swing3" class="swing_servo"/>
    <position name="lift3" joint="lift3" class="lift_servo"/>
    <position name="swing4" joint="swing4" class="swing_servo"/>
    <position name="lift4" joint="lift4" class="lift_servo"/>
    <position name="swing5" joint="swing5" class="swing_servo"/>
    <position name="lift5" joint="lift5" class="lift_servo"/>
    <position name="swing6" joint="swing6" class="swing_servo"/>
    <position name="lift6" joint="lift6" class="lift_servo"/>
    <position name="swing7" joint="swing7" class="swing_servo"/>
    <position name="lift7" joint="lift7" class="lift_servo"/>
    <position name="swing8" joint="swing8" class="swing_servo"/>
    <position name="lift8" joint="lift8" class="lift_servo"/>
    <position name="swing9" joint="swing9" class="swing_servo"/>
    <position name="lift9" joint="lift9" class="lift_servo"/>
    <position name="swing10" joint="swing10" class="swing_servo"/>
    <position name="lift10" joint="lift10" class="lift_servo"/>
    <position name="swing11" joint="swing11" class="swing_servo"/>
    <position name="lift11" joint="lift11" class="lift_servo"/>
    <position name="swing12" joint="swing12" class="swing_servo"/>
    <position name="lift12" joint="lift12" class="lift_servo"/>
  </actuator>

  <sensor>
    <!-- per foot: the normal force of its floor contacts (the touch sensor sums mj_contactForce
         over contacts inside the site) and where it is -->
    <touch name="foot1_force" site="foot1"/>
    <touch name="foot2_force" site="foot2"/>
    <touch name="foot3_force" site="foot3"/>
    <touch name="foot4_force" site="foot4"/>
    <touch name="foot5_force" site="foot5"/>
    <touch name="foot6_force" site="foot6"/>
    <touch name="foot7_force" site="foot7"/>
    <touch name="foot8_force" site="foot8"/>
    <touch name="foot9_force" site="foot9"/>
    <touch name="foot10_force" site="foot10"/>
    <touch name="foot11_force" site="foot11"/>
    <touch name="foot12_force" site="foot12"/>
    <framepos name="foot1_pos" objtype="site" objname="foot1"/>
    <framepos name="foot2_pos" objtype="site" objname="foot2"/>
    <framepos name="foot3_pos" objtype="site" objname="foot3"/>
    <framepos name="foot4_pos" objtype="site" objname="foot4"/>
    <framepos name="foot5_pos" objtype="site" objname="foot5"/>
    <framepos name="foot6_pos" objtype="site" objname="foot6"/>
    <framepos name="foot7_pos" objtype="site" objname="foot7"/>
    <framepos name="foot8_pos" objtype="site" objname="foot8"/>
    <framepos name="foot9_pos" objtype="site" objname="foot9"/>
    <framepos name="foot10_pos" objtype="site" objname="foot10"/>
    <framepos name="foot11_pos" objtype="site" objname="foot11"/>
    <framepos name="foot12_pos" objtype="site" objname="foot12"/>
    <!-- the whole robot's centre of mass, the torso touching the floor, its tilt -->
    <subtreecom name="com" body="torso"/>
    <touch name="torso_force" site="torso"/>
    <framezaxis name="torso_up" objtype="body" objname="torso"/>
    <actuatorfrc name="swing1_torque" actuator="swing1"/>
    <actuatorfrc name="lift1_torque" actuator="lift1"/>
    <actuatorfrc name="swing2_torque" actuator="swing2"/>
    <actuatorfrc name="lift2_torque" actuator="lift2"/>
    <actuatorfrc name="swing3_torque" actuator="swing3"/>
    <actuatorfrc name="lift3_torque" actuator="lift3"/>
    <actuatorfrc name="swing4_torque" actuator="swing4"/>
    <actuatorfrc name="lift4_torque" actuator="lift4"/>
    <actuatorfrc name="swing5_torque" actuator="swing5"/>
    <actuatorfrc name="lift5_torque" actuator="lift5"/>
    <actuatorfrc name="swing6_torque" actuator="swing6"/>
    <actuatorfrc name="lift6_torque" actuator="lift6"/>
    <actuatorfrc name="swing7_torque" actuator="swing7"/>
    <actuatorfrc name="lift7_torque" actuator="lift7"/>
    <actuatorfrc name="swing8_torque" actuator="swing8"/>
    <actuatorfrc name="lift8_torque" actuator="lift8"/>
    <actuatorfrc name="swing9_torque" actuator="swing9"/>
    <actuatorfrc name="lift9_torque" actuator="lift9"/>
    <actuatorfrc name="swing10_torque" actuator="swing10"/>
    <actuatorfrc name="lift10_torque" actuator="lift10"/>
    <actuatorfrc name="swing11_torque" actuator="swing11"/>
    <actuatorfrc name="lift11_torque" actuator="lift11"/>
    <actuatorfrc name="swing12_torque" actuator="swing12"/>
    <actuatorfrc name="lift12_torque" actuator="lift12"/>
  </sensor>

  <keyframe>
    <!-- home: the neutral standing pose, the model's reference pose qpos0: the torso level at
         the hips' height 0.092 m, every leg straight out sideways (swing 0) and down (lift 0)
         with its foot on the floor, every servo holding 0. Written without values, so that it
         compiles for every body the code builds: breaking a leg removes its joints and servos,
         which shortens qpos and ctrl. -->
    <key name="home"/>
  </keyframe>
</mujoco>
