<!--
  Vision-based reaching (Hafez et al., "Curious Meta-Controller", Sec. V-A): a planar 3-DoF arm with a
  two-finger gripper on a table, a red cylinder target and a ceiling camera (84x84 RGB).

  Link lengths l = (0.30, 0.16, 0.08) m, measured joint to joint and, for the last link, joint 3 to the
  gripper centre c^g (site "gripper"): total length L = 0.54 m, target zone radius 0.1 L = 0.054 m,
  zone area / reachable area ~ 0.020 with every joint in [-pi/2, pi/2] (tests/test_reach.py checks it).

  Everything here is chosen for MJX speed (see cmc_jax/envs/reach.py for the numbers):
  - no contacts and no constraints at all (contype/conaffinity 0, contact and constraint flags off);
    joint ranges are enforced by clipping the position targets, so joints are unlimited;
  - armature 1 dominates the link inertia (links weigh grams: +0.7% at most), so each joint is a decoupled
    second-order system I q'' = kp (u - q) - d q' whose discrete response is known in closed form;
  - the target is a mocap body, so its position lives in mocap_pos (no extra DoF to integrate).
-->
<mujoco model="cmc_reach">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.02" integrator="Euler" iterations="1" ls_iterations="1">
    <flag contact="disable" constraint="disable"/>
  </option>

  <visual>
    <global offwidth="256" offheight="256"/>
    <quality shadowsize="2048"/>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.3 0.3 0.3" specular="0 0 0"/>
  </visual>

  <default>
    <geom contype="0" conaffinity="0" density="50"/>
    <joint type="hinge" axis="0 0 1" armature="1" damping="400" limited="false"/>
    <position kp="10000" ctrlrange="-1.5707963 1.5707963"/>
    <default class="link">
      <geom type="capsule" size="0.022" rgba="0.22 0.38 0.72 1"/>
    </default>
    <default class="motor">
      <geom type="cylinder" size="0.03 0.025" rgba="0.15 0.15 0.17 1"/>
    </default>
    <default class="finger">
      <geom type="box" size="0.026 0.011 0.015" rgba="0.95 0.75 0.1 1"/>
    </default>
  </default>

  <worldbody>
    <light name="sun" pos="0.15 0 2.5" dir="0 0 -1" directional="true" diffuse="0.5 0.5 0.5"
           specular="0.1 0.1 0.1" castshadow="true"/>
    <geom name="table" type="box" pos="0.15 0 -0.02" size="0.75 0.75 0.02" rgba="0.55 0.56 0.58 1"/>
    <geom name="pedestal" type="cylinder" pos="0 0 0.01" size="0.05 0.01" rgba="0.3 0.3 0.32 1"/>
    <camera name="ceiling" pos="0.15 0 1.6" xyaxes="1 0 0 0 1 0" fovy="42"/>

    <body name="link1" pos="0 0 0.05">
      <joint name="j1"/>
      <geom class="motor" pos="0 0 0"/>
      <geom class="link" fromto="0 0 0 0.30 0 0"/>
      <body name="link2" pos="0.30 0 0">
        <joint name="j2"/>
        <geom class="motor" size="0.025 0.022"/>
        <geom class="link" fromto="0 0 0 0.16 0 0"/>
        <body name="link3" pos="0.16 0 0">
          <joint name="j3"/>
          <geom class="motor" size="0.022 0.02"/>
          <geom class="link" fromto="0 0 0 0.035 0 0"/>
          <geom name="palm" type="box" pos="0.038 0 0" size="0.011 0.058 0.015"
                rgba="0.95 0.75 0.1 1"/>
          <geom name="finger_left" class="finger" pos="0.075 0.047 0"/>
          <geom name="finger_right" class="finger" pos="0.075 -0.047 0"/>
          <site name="gripper" pos="0.08 0 0" size="0.005" rgba="0 0 0 0"/>
        </body>
      </body>
    </body>

    <body name="target" mocap="true" pos="0.4 0 0.05">
      <geom name="target" type="cylinder" size="0.035 0.03" rgba="0.9 0.05 0.05 1"/>
    </body>
  </worldbody>

  <actuator>
    <position name="a1" joint="j1"/>
    <position name="a2" joint="j2"/>
    <position name="a3" joint="j3"/>
  </actuator>
</mujoco>
