<!--
  Vision-based grasping (Hafez et al., Curious Meta-Controller, Sec. V-B): a child-sized humanoid
  seated at a table, a red glass on the table. Our own model, built from primitives only.

  Frame: the robot faces +x, its right is -y, z is up; the table top is the plane z = 0.45.
  Controlled: the right shoulder's vertical hinge (range +-100 deg) sweeps the hand on a horizontal
  arc at glass height; the other arm joints are frozen into that pose (the arm is one rigid body).
  The hand's palm faces the +theta direction of the sweep; two index fingers (outer side of the
  palm, one above the other) and a thumb (inner side) close around a glass that enters the palm
  from the front. Each finger is one hinge with a rigid bend; the three hinges are driven together
  by the env, which writes one open/close command to their position actuators.

  Collisions: only explicit <pair>s are checked (every geom has contype = conaffinity = 0), and
  only capsule-capsule and plane-cylinder pairs, which MJX computes in closed form (its
  capsule-cylinder routine is an iterative SDF search, and it has no cylinder-box at all). The
  glass is therefore a cylinder for the table (flat base: it stands and can be knocked over) plus
  a coincident capsule for the hand (same side wall; its rounded caps stay inside the cylinder).
-->
<mujoco model="cmc_grasp">
  <compiler angle="degree" autolimits="true"/>
  <!-- The env keeps its per-episode state in Data, so that wrappers that swap Data on reset
       (auto-reset) reset it too: userdata = (steps taken, direction of the last shoulder move). -->
  <size nuserdata="2"/>

  <!-- Solver loop counts dominate MJX's cost; the env sets iterations and ls_iterations from its
       constructor (cmc_jax/envs/grasp.py measures the trade-off), these are its defaults. -->
  <option timestep="0.01" iterations="4" ls_iterations="2" cone="pyramidal"/>

  <visual>
    <!-- render_quality="fast" turns shadows off (cmc_jax/envs/render.py); "high" keeps them. -->
    <quality shadowsize="1024"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <global offwidth="256" offheight="128"/>
  </visual>

  <default>
    <geom contype="0" conaffinity="0" condim="3" solref="0.02 1" solimp="0.9 0.95 0.001"/>
    <default class="body">
      <geom rgba="0.92 0.92 0.9 1" group="1"/>
    </default>
    <default class="dark">
      <geom rgba="0.25 0.25 0.28 1" group="1"/>
    </default>
    <default class="finger">
      <geom type="capsule" size="0.009" rgba="0.95 0.95 0.93 1" group="1" mass="0.01"/>
      <joint type="hinge" axis="0 0 1" range="-45 60" damping="0.03" armature="0.0003"/>
    </default>
    <default class="collision">
      <geom group="3" rgba="0 1 0 0.3"/>
    </default>
  </default>

  <asset>
    <material name="floor" rgba="0.35 0.37 0.4 1"/>
    <material name="table" rgba="0.16 0.26 0.42 1" specular="0"/>
    <material name="wood" rgba="0.3 0.22 0.15 1"/>
    <material name="glass" rgba="0.95 0.05 0.05 1" specular="0.3"/>
  </asset>

  <worldbody>
    <light name="key" pos="-0.3 -0.6 2.0" dir="0.3 0.4 -1" diffuse="0.6 0.6 0.6" castshadow="true"/>
    <geom name="floor" type="plane" size="6 6 0.1" material="floor" group="1"/>

    <!-- Table: the plane is the collision surface and the visible top; legs and apron are looks. -->
    <geom name="table_top" type="plane" pos="0.25 -0.1 0.45" size="0.3 0.5 0.01" material="table"
          group="1"/>
    <geom name="table_apron" type="box" pos="0.25 -0.1 0.42" size="0.3 0.5 0.025" material="wood"
          group="1"/>
    <geom name="table_leg1" type="box" pos="0.52 0.37 0.205" size="0.02 0.02 0.205" material="wood"
          group="1"/>
    <geom name="table_leg2" type="box" pos="0.52 -0.57 0.205" size="0.02 0.02 0.205"
          material="wood" group="1"/>
    <geom name="table_leg3" type="box" pos="-0.02 0.37 0.205" size="0.02 0.02 0.205"
          material="wood" group="1"/>
    <geom name="table_leg4" type="box" pos="-0.02 -0.57 0.205" size="0.02 0.02 0.205"
          material="wood" group="1"/>

    <!-- Seated child-sized humanoid (looks only, apart from the right arm). -->
    <body name="torso" pos="-0.14 0 0">
      <geom name="seat" class="dark" type="box" pos="-0.02 0 0.31" size="0.14 0.16 0.02"/>
      <geom name="pelvis" class="body" type="box" pos="0 0 0.37" size="0.07 0.1 0.04"/>
      <geom name="chest" class="body" type="box" pos="0 0 0.56" size="0.065 0.11 0.15"/>
      <geom name="neck" class="dark" type="capsule" fromto="0 0 0.71 0 0 0.77" size="0.025"/>
      <geom name="head" class="body" type="sphere" pos="0.01 0 0.85" size="0.085"/>
      <geom name="eye_l" class="dark" type="sphere" pos="0.085 0.03 0.865" size="0.012"/>
      <geom name="eye_r" class="dark" type="sphere" pos="0.085 -0.03 0.865" size="0.012"/>
      <geom name="thigh_l" class="dark" type="capsule" fromto="0 0.06 0.35 0.2 0.06 0.35"
            size="0.035"/>
      <geom name="thigh_r" class="dark" type="capsule" fromto="0 -0.06 0.35 0.2 -0.06 0.35"
            size="0.035"/>
      <geom name="shin_l" class="dark" type="capsule" fromto="0.2 0.06 0.35 0.2 0.06 0.05"
            size="0.03"/>
      <geom name="shin_r" class="dark" type="capsule" fromto="0.2 -0.06 0.35 0.2 -0.06 0.05"
            size="0.03"/>
      <!-- Left arm hangs beside the chest, out of the right hand's way. -->
      <geom name="l_upper_arm" class="body" type="capsule" fromto="0 0.14 0.68 0.02 0.15 0.5"
            size="0.025"/>
      <geom name="l_forearm" class="body" type="capsule" fromto="0.02 0.15 0.5 0.17 0.15 0.42"
            size="0.022"/>
      <geom name="l_hand" class="body" type="sphere" pos="0.19 0.15 0.41" size="0.03"/>

      <!-- Right arm: the controlled shoulder hinge; elbow and wrist frozen so that the hand moves
           on a horizontal arc of radius ~0.32 m at glass-centre height (z = 0.51). -->
      <body name="r_upper_arm" pos="0 -0.13 0.7">
        <joint name="r_shoulder" type="hinge" axis="0 0 1" range="-100 100" damping="5.2"
               armature="0.02"/>
        <geom name="r_shoulder_ball" class="dark" type="sphere" size="0.035" mass="0.1"/>
        <geom name="r_upper_arm" class="body" type="capsule" fromto="0 0 0 0.1 0 -0.12"
              size="0.025" mass="0.3"/>
        <geom name="r_forearm" class="body" type="capsule" fromto="0.1 0 -0.12 0.26 0 -0.19"
              size="0.022" mass="0.25"/>
        <geom name="r_palm" class="body" type="box" pos="0.32 0 -0.19" size="0.055 0.011 0.035"
              mass="0.1"/>
        <geom name="r_palm_col" class="collision" type="capsule" fromto="0.275 0 -0.19 0.365 0 -0.19"
              size="0.015"/>
        <site name="hand_center" pos="0.32 0.047 -0.19" size="0.005" group="4"/>

        <body name="r_index1" pos="0.365 0.012 -0.168">
          <joint name="r_index1" class="finger"/>
          <geom name="r_index1_prox" class="finger" fromto="0 0 0 0 0.06 0"/>
          <geom name="r_index1_dist" class="finger" fromto="0 0.06 0 -0.022 0.082 0"/>
        </body>
        <body name="r_index2" pos="0.365 0.012 -0.212">
          <joint name="r_index2" class="finger"/>
          <geom name="r_index2_prox" class="finger" fromto="0 0 0 0 0.06 0"/>
          <geom name="r_index2_dist" class="finger" fromto="0 0.06 0 -0.022 0.082 0"/>
        </body>
        <!-- The thumb's axis points down so that a positive angle closes it like the fingers. -->
        <body name="r_thumb" pos="0.275 0.012 -0.19">
          <joint name="r_thumb" class="finger" axis="0 0 -1"/>
          <geom name="r_thumb_prox" class="finger" fromto="0 0 0 0 0.06 0"/>
          <geom name="r_thumb_dist" class="finger" fromto="0 0.06 0 0.022 0.082 0"/>
        </body>
      </body>
    </body>

    <!-- The target: a red glass, 6 cm wide and 12 cm tall, free to slide and fall over. Reset
         moves it onto the hand's arc. -->
    <body name="glass" pos="0.2 -0.1 0.51">
      <freejoint name="glass"/>
      <inertial pos="0 0 0" mass="0.1" diaginertia="1.425e-4 1.425e-4 4.5e-5"/>
      <geom name="glass" type="cylinder" size="0.03 0.06" material="glass" group="1"/>
      <geom name="glass_col" class="collision" type="capsule" size="0.03 0.03"/>
      <site name="glass_center" size="0.005" group="4"/>
    </body>

    <!-- Behind and above the head, over the right shoulder (the paper's Fig. 7(b)): the head
         stays at the image's left edge and hides no part of the hand's arc over the table. -->
    <camera name="view" pos="-0.36 -0.44 1.35" xyaxes="0.512 -0.859 0 0.708 0.422 0.567"
            fovy="34"/>
  </worldbody>

  <contact>
    <pair name="glass_table" geom1="table_top" geom2="glass" friction="0.6 0.6 0.005 0.0001 0.0001"/>
    <pair name="palm_glass" geom1="r_palm_col" geom2="glass_col" friction="0.8 0.8 0.005 0.0001 0.0001"/>
    <pair name="index1p_glass" geom1="r_index1_prox" geom2="glass_col"
          friction="1.2 1.2 0.005 0.0001 0.0001"/>
    <pair name="index1d_glass" geom1="r_index1_dist" geom2="glass_col"
          friction="1.2 1.2 0.005 0.0001 0.0001"/>
    <pair name="index2p_glass" geom1="r_index2_prox" geom2="glass_col"
          friction="1.2 1.2 0.005 0.0001 0.0001"/>
    <pair name="index2d_glass" geom1="r_index2_dist" geom2="glass_col"
          friction="1.2 1.2 0.005 0.0001 0.0001"/>
    <pair name="thumbp_glass" geom1="r_thumb_prox" geom2="glass_col"
          friction="1.2 1.2 0.005 0.0001 0.0001"/>
    <pair name="thumbd_glass" geom1="r_thumb_dist" geom2="glass_col"
          friction="1.2 1.2 0.005 0.0001 0.0001"/>
  </contact>

  <actuator>
    <position name="r_shoulder" joint="r_shoulder" kp="120" ctrlrange="-1.7453 1.7453"
              forcerange="-40 40"/>
    <position name="r_index1" joint="r_index1" kp="0.6" ctrlrange="-0.7854 1.0472" forcerange="-0.3 0.3"/>
    <position name="r_index2" joint="r_index2" kp="0.6" ctrlrange="-0.7854 1.0472" forcerange="-0.3 0.3"/>
    <position name="r_thumb" joint="r_thumb" kp="0.6" ctrlrange="-0.7854 1.0472" forcerange="-0.3 0.3"/>
  </actuator>
</mujoco>
