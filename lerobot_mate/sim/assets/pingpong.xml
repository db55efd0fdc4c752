<!--
  Table-tennis cell: ITTF table and net, a 40 mm / 2.7 g ball with air drag and Magnus lift, and the
  Z1-on-gantry robot (included from lerobot_mate/sim/assets/z1_gantry.xml, which the loader passes
  in as an asset).

  Contacts are explicit <pair>s (every geom has contype = conaffinity = 0), so the ball touches only
  the table, the net, the floor and the paddle, and the robot never collides with anything.
  Restitution comes from negative solref = (-stiffness, -damping): a positive solref with a small
  damping ratio adds energy at these time steps, and the default one does not bounce at all. The
  table's damping is calibrated so a 30 cm drop bounces to about 23 cm (ITTF law 2.1.3); the paddle is
  stiffer and more damped (normal COR about 0.85, like a racket) and thick enough not to be tunnelled.
  The ball's fluid coefficients give a drag coefficient of 0.5 (0.14 |v| v per unit mass) and
  C_M = 1 Magnus lift; the env rescales the Magnus coefficient when spin is switched off.
-->
<mujoco model="pingpong">
  <compiler angle="radian" autolimits="true"/>
  <!-- 0.5 ms steps: a 20 m/s ball moves 1 cm per step, half its radius, and the stiff paddle contact
       (k = 1e6) stays stable. Fluid forces need air density and viscosity. -->
  <option timestep="0.0005" integrator="implicitfast" density="1.225" viscosity="1.8e-5"/>

  <visual>
    <!-- Shadows and multisampling dominate software (llvmpipe) rendering cost. -->
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="640" offheight="480"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
  </visual>

  <asset>
    <texture name="floor_grid" type="2d" builtin="checker" rgb1="0.36 0.25 0.2" rgb2="0.33 0.22 0.18" width="64"
      height="64"/>
    <material name="floor" texture="floor_grid" texrepeat="12 12"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.6 0.7" rgb2="0.2 0.22 0.28" width="32" height="32"/>
  </asset>

  <default>
    <default class="scene">
      <geom contype="0" conaffinity="0"/>
      <default class="table_line">
        <geom type="box" rgba="0.95 0.95 0.95 1"/>
      </default>
      <default class="table_leg">
        <geom type="box" rgba="0.15 0.15 0.15 1" size="0.03 0.03 0.37"/>
      </default>
    </default>
  </default>

  <include file="z1_gantry.xml"/>

  <worldbody>
    <light name="overhead" pos="0 0 4" dir="0 0 -1" directional="true" castshadow="false" diffuse="0.5 0.5 0.5"/>
    <camera name="front" pos="-3.3 0 1.75" xyaxes="0 -1 0 0.3113 0 0.9503" fovy="42"/>
    <camera name="side" pos="-0.7 -2.7 1.45" xyaxes="1 0 0 0 0.1996 0.9799" fovy="55"/>

    <geom name="floor" class="scene" type="plane" size="6 6 0.1" material="floor"/>

    <!-- ITTF table: 2.74 x 1.525 m, playing surface 0.76 m above the floor, 3 cm top. -->
    <geom name="table" class="scene" type="box" pos="0 0 0.745" size="1.37 0.7625 0.015" rgba="0.05 0.2 0.45 1"/>
    <geom class="table_line" pos="1.36 0 0.7602" size="0.01 0.7625 0.0002"/>
    <geom class="table_line" pos="-1.36 0 0.7602" size="0.01 0.7625 0.0002"/>
    <geom class="table_line" pos="0 0.7525 0.7602" size="1.37 0.01 0.0002"/>
    <geom class="table_line" pos="0 -0.7525 0.7602" size="1.37 0.01 0.0002"/>
    <geom class="table_line" pos="0 0 0.7602" size="1.37 0.0015 0.0002"/>
    <geom class="table_leg" pos="1.2 0.65 0.37"/>
    <geom class="table_leg" pos="1.2 -0.65 0.37"/>
    <geom class="table_leg" pos="-1.2 0.65 0.37"/>
    <geom class="table_leg" pos="-1.2 -0.65 0.37"/>

    <!-- Net: 15.25 cm high, overhanging each side line by 15.25 cm. Group 2: see-through, so it does not
         occlude ground-truth track points. -->
    <geom name="net" class="scene" group="2" type="box" pos="0 0 0.83625" size="0.004 0.915 0.07625" rgba="0.9 0.9 0.9 0.45"/>
    <geom class="scene" group="2" type="box" pos="0 0 0.9105" size="0.006 0.915 0.0025" rgba="1 1 1 1"/>

    <body name="ball" pos="1.6 0 1.0">
      <freejoint name="ball_joint"/>
      <!-- Thin celluloid shell: I = 2/3 m r^2. -->
      <inertial pos="0 0 0" mass="0.0027" diaginertia="7.2e-7 7.2e-7 7.2e-7"/>
      <geom name="ball" class="scene" type="sphere" size="0.02" rgba="1 0.55 0.1 1" fluidshape="ellipsoid"
        fluidcoef="0.25 0.25 1.5 1.0 1.0"/>
    </body>
  </worldbody>

  <contact>
    <pair name="ball_table" geom1="ball" geom2="table" condim="3" friction="0.25 0.25" solref="-1e5 -18"
      solimp="0.99 0.99 0.001 0.5 2"/>
    <pair name="ball_paddle" geom1="ball" geom2="paddle_collision" condim="3" friction="0.4 0.4"
      solref="-1e6 -120" solimp="0.99 0.99 0.001 0.5 2"/>
    <!-- The net is slack: it absorbs the ball (critically damped) instead of bouncing it. -->
    <pair name="ball_net" geom1="ball" geom2="net" condim="3" friction="0.5 0.5" solref="0.01 1"/>
    <pair name="ball_floor" geom1="ball" geom2="floor" condim="3" friction="0.5 0.5" solref="-1e5 -60"
      solimp="0.99 0.99 0.001 0.5 2"/>
  </contact>
</mujoco>
