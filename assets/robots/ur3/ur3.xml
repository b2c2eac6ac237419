<!--
  Universal Robots UR3, written for grare-sim from the published DH parameters
  and the UR3 datasheet (see README.md beside this file for every source).
  Kinematic chain: body i sits at DH frame {i-1} and turns about its local z;
  the child offset is (a_i, 0, d_i) with the twist Rx(alpha_i).
-->
<mujoco model="ur3">
  <compiler angle="radian" autolimits="true" inertiafromgeom="true"/>

  <default>
    <default class="ur3">
      <joint axis="0 0 1" range="-6.283185 6.283185" armature="0.1" damping="1" frictionloss="0.1"/>
      <!-- position servos; gains tuned so the arm holds a target to < 1 mrad at rest (gravity compensated) -->
      <position ctrlrange="-6.283185 6.283185" kp="2000" dampratio="1"/>
      <default class="ur3_visual">
        <geom type="cylinder" contype="0" conaffinity="0" group="2" density="0" material="ur_grey"/>
      </default>
      <default class="ur3_collision">
        <geom type="capsule" group="3" contype="1" conaffinity="1" condim="3" friction="0.8 0.005 0.0001" rgba="0.8 0.2 0.2 0.4"/>
      </default>
      <default class="size3">
        <!-- UR3 base/shoulder joints: 56 N m rated (UR3 datasheet, size 2 joints) -->
        <position forcerange="-56 56"/>
      </default>
      <default class="size2">
        <!-- UR3 elbow: 28 N m -->
        <position forcerange="-28 28"/>
      </default>
      <default class="size1">
        <!-- UR3 wrists: 12 N m -->
        <joint armature="0.05"/>
        <position kp="500" forcerange="-12 12"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="ur_grey" rgba="0.72 0.74 0.76 1" specular="0.5" shininess="0.4"/>
    <material name="ur_blue" rgba="0.40 0.60 0.80 1" specular="0.3" shininess="0.3"/>
    <material name="ur_dark" rgba="0.15 0.15 0.16 1"/>
  </asset>

  <worldbody>
    <body name="base" childclass="ur3">
      <!-- base mass 2.0 kg (ur_description ur3 default_kinematics / datasheet total 11 kg) -->
      <geom class="ur3_visual" size="0.064 0.0215" pos="0 0 0.0215" material="ur_grey"/>
      <geom class="ur3_visual" size="0.058 0.012" pos="0 0 0.055" material="ur_blue"/>
      <geom class="ur3_collision" type="cylinder" size="0.064 0.034" pos="0 0 0.034" mass="2.0"/>
      <body name="shoulder_link" gravcomp="1">
        <joint name="shoulder_pan_joint" class="size3"/>
        <geom class="ur3_visual" size="0.045 0.0575" pos="0 0 0.095"/>
        <geom class="ur3_visual" size="0.046 0.060" pos="0 -0.0 0.1519" quat="0.7071068 0.7071068 0 0" material="ur_blue"/>
        <geom class="ur3_collision" size="0.046 0.04" pos="0 0 0.11" mass="2.0"/>
        <body name="upper_arm_link" pos="0 0 0.1519" quat="0.7071068 0.7071068 0 0" gravcomp="1">
          <joint name="shoulder_lift_joint" class="size3"/>
          <!-- the upper-arm tube sits 0.1198 m along the joint axis (ur_description shoulder offset) -->
          <geom class="ur3_visual" size="0.046 0.06" pos="0 0 0.06"/>
          <geom class="ur3_visual" type="capsule" fromto="-0.03 0 0.12 -0.21 0 0.12" size="0.038"/>
          <geom class="ur3_visual" size="0.040 0.05" pos="-0.24365 0 0.07" material="ur_blue"/>
          <geom class="ur3_collision" fromto="-0.035 0 0.12 -0.21 0 0.12" size="0.042" mass="3.42"/>
          <body name="forearm_link" pos="-0.24365 0 0" gravcomp="1">
            <joint name="elbow_joint" class="size2"/>
            <!-- forearm tube at 0.1198 - 0.0925 = 0.0273 m along the joint axis -->
            <geom class="ur3_visual" type="capsule" fromto="-0.02 0 0.0273 -0.19 0 0.0273" size="0.030"/>
            <geom class="ur3_collision" fromto="-0.025 0 0.0273 -0.19 0 0.0273" size="0.034" mass="1.26"/>
            <body name="wrist_1_link" pos="-0.21325 0 0" gravcomp="1">
              <joint name="wrist_1_joint" class="size1"/>
              <geom class="ur3_visual" size="0.032 0.0425" pos="0 0 0.07" material="ur_blue"/>
              <geom class="ur3_collision" size="0.034 0.03" pos="0 0 0.07" mass="0.8"/>
              <body name="wrist_2_link" pos="0 0 0.11235" quat="0.7071068 0.7071068 0 0" gravcomp="1">
                <joint name="wrist_2_joint" class="size1"/>
                <geom class="ur3_visual" size="0.032 0.035" pos="0 0 0.05" material="ur_grey"/>
                <geom class="ur3_collision" size="0.034 0.025" pos="0 0 0.05" mass="0.8"/>
                <body name="wrist_3_link" pos="0 0 0.08535" quat="0.7071068 -0.7071068 0 0" gravcomp="1">
                  <joint name="wrist_3_joint" class="size1"/>
                  <geom class="ur3_visual" size="0.032 0.025" pos="0 0 0.055" material="ur_blue"/>
                  <geom class="ur3_visual" size="0.0315 0.002" pos="0 0 0.0799" material="ur_dark"/>
                  <geom class="ur3_collision" type="cylinder" size="0.034 0.014" pos="0 0 0.066" mass="0.35"/>
                  <!-- tool flange: d6 = 0.0819 m; z out of the flange -->
                  <site name="attachment_site" pos="0 0 0.0819" size="0.005" rgba="1 0 0 0" group="4"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <!-- the base is welded to the world, so MuJoCo's parent-child filter does not cover this pair -->
    <exclude body1="base" body2="shoulder_link"/>
  </contact>

  <actuator>
    <position name="shoulder_pan" joint="shoulder_pan_joint" class="size3"/>
    <position name="shoulder_lift" joint="shoulder_lift_joint" class="size3"/>
    <position name="elbow" joint="elbow_joint" class="size2"/>
    <position name="wrist_1" joint="wrist_1_joint" class="size1"/>
    <position name="wrist_2" joint="wrist_2_joint" class="size1"/>
    <position name="wrist_3" joint="wrist_3_joint" class="size1"/>
  </actuator>
</mujoco>
