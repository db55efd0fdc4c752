<!--
  Unitree Z1 arm carrying a table-tennis paddle, on a 2-axis floor gantry.

  This file is the single source of the robot's kinematics and limits: the ping-pong scene includes it,
  and lerobot_mate.robots.z1_gantry_model reads joint ranges, speed limits, torque limits and the home
  pose from it for the LeRobot robot class and the scripted expert.

  Z1 kinematics (body offsets, joint axes and ranges), link masses and joint damping/friction follow
  mujoco_menagerie's unitree_z1 model (BSD-3-Clause, (c) Unitree Robotics), itself derived from Unitree's
  URDF; the geometry here is primitive shapes instead of the STL meshes. The torque limits are the ones
  of the Z1 actuators (30 N m; joint 2 has two motors, 60 N m, as in menagerie) and the speed limit is
  the Z1's 3.1415 rad/s for every joint.

  World frame = the table-tennis cell: origin on the floor under the table centre, x towards the
  opponent, z up. The gantry's lateral axis (gantry_y) runs along the robot's baseline behind the
  table; its fore-aft axis (gantry_x) rides on it and carries the arm base 0.50 m above the floor.

  Servos: each joint has a position actuator (stiffness kp, no damping) and a velocity actuator
  (damping kv) so the drive computes tau = kp (q_ref - q) + kv (qd_ref - qd), as the Z1's low-level
  command does; actuatorfrcrange caps the sum at the joint's torque/force limit and gravity
  compensation (the SDK's inverse-dynamics feed-forward) counts against that cap. The gains are
  simulation choices, not Unitree values.
-->
<mujoco model="z1_gantry">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="z1_gantry">
      <geom contype="0" conaffinity="0" group="1"/>
      <default class="link">
        <geom rgba="0.18 0.18 0.2 1"/>
      </default>
      <default class="joint_cap">
        <geom rgba="0.75 0.75 0.78 1"/>
      </default>
      <default class="gantry_frame">
        <geom rgba="0.45 0.47 0.5 1"/>
      </default>
      <default class="arm_joint">
        <joint damping="1" frictionloss="1" actuatorgravcomp="true"/>
      </default>
      <default class="rail">
        <joint type="slide" damping="20" frictionloss="5"/>
      </default>
      <default class="arm_stiffness">
        <general biastype="affine" gainprm="1500" biasprm="0 -1500 0"/>
      </default>
      <default class="wrist_stiffness">
        <general biastype="affine" gainprm="300" biasprm="0 -300 0"/>
      </default>
      <default class="rail_stiffness">
        <general biastype="affine" gainprm="20000" biasprm="0 -20000 0"/>
      </default>
    </default>
  </default>

  <worldbody>
    <!-- Fixed lateral rail (visual only). -->
    <geom name="rail_lateral" class="gantry_frame" type="box" pos="-1.95 0 0.30" size="0.06 1.10 0.04"/>
    <geom name="rail_post_left" class="gantry_frame" type="box" pos="-1.95 1.05 0.13" size="0.05 0.05 0.13"/>
    <geom name="rail_post_right" class="gantry_frame" type="box" pos="-1.95 -1.05 0.13" size="0.05 0.05 0.13"/>

    <body name="gantry_lateral_carriage" childclass="z1_gantry" pos="-1.95 0 0.38">
      <inertial pos="0 0 0" mass="4.0" diaginertia="0.12 0.02 0.12"/>
      <joint name="gantry_y" class="rail" axis="0 1 0" range="-0.8 0.8" actuatorfrcrange="-250 250"/>
      <!-- The short fore-aft rail carried by the lateral carriage. -->
      <geom class="gantry_frame" type="box" size="0.40 0.06 0.03"/>

      <body name="gantry_forward_carriage" pos="0 0 0.06">
        <inertial pos="0 0 0.08" mass="3.0" diaginertia="0.03 0.03 0.02"/>
        <joint name="gantry_x" class="rail" axis="1 0 0" range="-0.35 0.35" actuatorfrcrange="-150 150"/>
        <geom class="gantry_frame" type="box" pos="0 0 0.02" size="0.10 0.10 0.02"/>
        <geom class="gantry_frame" type="cylinder" pos="0 0 0.05" size="0.05 0.01"/>

        <!-- Z1 base (link00), 0.50 m above the floor. -->
        <body name="link00" pos="0 0 0.06">
          <inertial pos="-0.0033 -0.0001 0.025" mass="0.472" diaginertia="0.00053 0.00042 0.00038"/>
          <geom class="link" type="cylinder" pos="0 0 0.029" size="0.045 0.029"/>

          <body name="link01" pos="0 0 0.0585" gravcomp="1">
            <inertial pos="0 -0.0003 0.023" mass="0.673" diaginertia="0.00128 0.00084 0.00072"/>
            <joint name="joint1" class="arm_joint" axis="0 0 1" range="-2.61799 2.61799" actuatorfrcrange="-30 30"/>
            <geom class="link" type="cylinder" pos="0 0 0.02" size="0.042 0.022"/>

            <body name="link02" pos="0 0 0.045" gravcomp="1">
              <inertial pos="-0.110 0.0024 0.0016" mass="1.191" diaginertia="0.0247 0.0243 0.0010"/>
              <joint name="joint2" class="arm_joint" axis="0 1 0" range="0 2.96706" damping="2" frictionloss="2"
                actuatorfrcrange="-60 60"/>
              <geom class="joint_cap" type="cylinder" size="0.045 0.05" zaxis="0 1 0"/>
              <geom class="link" type="capsule" fromto="-0.04 0 0 -0.31 0 0" size="0.033"/>

              <body name="link03" pos="-0.35 0 0" gravcomp="1">
                <inertial pos="0.106 -0.0054 0.035" mass="0.839" diaginertia="0.0095 0.0094 0.00056"/>
                <joint name="joint3" class="arm_joint" axis="0 1 0" range="-2.87979 0" actuatorfrcrange="-30 30"/>
                <geom class="joint_cap" type="cylinder" size="0.04 0.045" zaxis="0 1 0"/>
                <geom class="link" type="capsule" fromto="0.03 0 0.02 0.19 0 0.057" size="0.03"/>

                <body name="link04" pos="0.218 0 0.057" gravcomp="1">
                  <inertial pos="0.044 0.0036 -0.0017" mass="0.564" diaginertia="0.00098 0.00094 0.00030"/>
                  <joint name="joint4" class="arm_joint" axis="0 1 0" range="-1.51844 1.51844" actuatorfrcrange="-30 30"/>
                  <geom class="joint_cap" type="cylinder" size="0.032 0.035" zaxis="0 1 0"/>
                  <geom class="link" type="capsule" fromto="0.02 0 0 0.06 0 0" size="0.028"/>

                  <body name="link05" pos="0.07 0 0" gravcomp="1">
                    <inertial pos="0.031 0 0.0065" mass="0.389" diaginertia="0.00056 0.00055 0.00017"/>
                    <joint name="joint5" class="arm_joint" axis="0 0 1" range="-1.3439 1.3439" actuatorfrcrange="-30 30"/>
                    <geom class="joint_cap" type="cylinder" size="0.03 0.03"/>

                    <body name="link06" pos="0.0492 0 0" gravcomp="1">
                      <inertial pos="0.024 -0.0002 -0.0014" mass="0.289" diaginertia="0.00018 0.00015 0.00015"/>
                      <joint name="joint6" class="arm_joint" axis="1 0 0" range="-2.79253 2.79253"
                        actuatorfrcrange="-30 30"/>
                      <geom class="link" type="cylinder" pos="0.025 0 0" size="0.03 0.025" zaxis="1 0 0"/>

                      <!-- Paddle as a face plate on the flange, cocked 30 deg up about link06's y axis:
                           returns need the face tilted 15-45 deg up, which this puts mid-range for the
                           wrist instead of at its limits. Face normal = the paddle body's x axis. The
                           collision cylinder is 4 cm thick so a 20 m/s ball cannot sink through it (soft
                           contacts penetrate about v / sqrt(k)); the rubber face is its front (+x) end. -->
                      <body name="paddle" pos="0.05 0 0" euler="0 -0.5236 0" gravcomp="1">
                        <inertial pos="0.1 0 0" mass="0.17" diaginertia="0.00048 0.00027 0.00027"/>
                        <geom name="paddle_handle" class="joint_cap" type="cylinder" pos="0.045 0 0" size="0.012 0.045"
                          zaxis="1 0 0"/>
                        <geom name="paddle_blade" type="cylinder" pos="0.096 0 0" size="0.076 0.004" zaxis="1 0 0"
                          rgba="0.1 0.1 0.1 1"/>
                        <geom name="paddle_rubber" type="cylinder" pos="0.1275 0 0" size="0.075 0.0025" zaxis="1 0 0"
                          rgba="0.8 0.08 0.08 1"/>
                        <geom name="paddle_collision" type="cylinder" pos="0.11 0 0" size="0.075 0.02" zaxis="1 0 0"
                          group="3" rgba="0 1 0 0.2"/>
                        <site name="paddle_face" pos="0.13 0 0" size="0.005" group="4"/>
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

  <!-- Position half of each servo, in the order of the 8-D action/agent_pos vector. -->
  <actuator>
    <general name="gantry_x" class="rail_stiffness" joint="gantry_x"/>
    <general name="gantry_y" class="rail_stiffness" joint="gantry_y"/>
    <general name="joint1" class="arm_stiffness" joint="joint1"/>
    <general name="joint2" class="arm_stiffness" joint="joint2"/>
    <general name="joint3" class="arm_stiffness" joint="joint3"/>
    <general name="joint4" class="wrist_stiffness" joint="joint4"/>
    <general name="joint5" class="wrist_stiffness" joint="joint5"/>
    <general name="joint6" class="wrist_stiffness" joint="joint6"/>
    <!-- Velocity half: ctrl = reference joint velocity. -->
    <velocity name="gantry_x_damping" joint="gantry_x" kv="800"/>
    <velocity name="gantry_y_damping" joint="gantry_y" kv="1200"/>
    <velocity name="joint1_damping" joint="joint1" kv="40"/>
    <velocity name="joint2_damping" joint="joint2" kv="60"/>
    <velocity name="joint3_damping" joint="joint3" kv="30"/>
    <velocity name="joint4_damping" joint="joint4" kv="6"/>
    <velocity name="joint5_damping" joint="joint5" kv="4"/>
    <velocity name="joint6_damping" joint="joint6" kv="2"/>
  </actuator>

  <custom>
    <!-- Per-joint speed limits (m/s for the rails, rad/s for the arm), in actuator order. The Z1 joints
         are limited to 3.1415 rad/s; the rails to speeds typical of belt-driven linear axes. -->
    <numeric name="max_velocity" data="2.0 2.5 3.1415 3.1415 3.1415 3.1415 3.1415 3.1415"/>
    <!-- Ready pose: rails centred, Z1 at menagerie's "home" keyframe (paddle face 0.86 m up, towards the net, tilted 30 deg up). -->
    <numeric name="home_position" data="0 0 0 0.785 -0.261 -0.523 0 0"/>
  </custom>
</mujoco>
