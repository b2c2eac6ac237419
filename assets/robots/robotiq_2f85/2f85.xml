<!--
  Robotiq 2F-85, simplified for grare-sim: two parallel slide fingers coupled
  by a joint equality and driven by one position actuator on a fixed tendon
  (the "slide + equality + tendon" gripper measured in
  shared/reference/mujoco_grasping.md). Frame: z along the approach (out of the
  flange), y the closing direction. Dimensions mirror grare_sim/gripper.py.
  A D435-like camera is mounted on the gripper body, looking along +z.
-->
<mujoco model="robotiq_2f85">
  <compiler angle="radian" autolimits="true" inertiafromgeom="true"/>

  <default>
    <default class="2f85">
      <default class="2f85_visual">
        <geom type="box" contype="0" conaffinity="0" group="2" density="0" material="rq_black"/>
      </default>
      <default class="2f85_collision">
        <geom type="box" group="3" contype="1" conaffinity="1" condim="3" friction="0.8 0.005 0.0001" rgba="0.2 0.8 0.2 0.4"/>
        <default class="2f85_pad">
          <!-- measured pad settings (mujoco_grasping.md): priority 1, condim 4, stiff solref/solimp -->
          <geom priority="1" condim="4" friction="1 0.01 0.0001" solref="0.004 1" solimp="0.99 0.999 0.001 0.5 2"/>
        </default>
      </default>
      <!-- 0 = open (85 mm gap, datasheet stroke), 0.0425 = closed; stiff limits stop overrun -->
      <joint type="slide" range="0 0.0425" damping="2" armature="0.01" solreflimit="0.004 1"/>
    </default>
  </default>

  <asset>
    <material name="rq_black" rgba="0.12 0.12 0.13 1" specular="0.3"/>
    <material name="rq_grey" rgba="0.55 0.56 0.58 1" specular="0.5"/>
    <material name="rq_pad" rgba="0.25 0.25 0.27 1"/>
    <material name="d435" rgba="0.32 0.33 0.36 1" specular="0.2"/>
    <material name="lens" rgba="0.02 0.02 0.03 1" specular="0.9"/>
  </asset>

  <worldbody>
    <body name="gripper" childclass="2f85" gravcomp="1">
      <!-- 2F-85 mass 0.925 kg (datasheet): 0.725 kg body + 2 x 0.1 kg fingers -->
      <geom class="2f85_visual" type="cylinder" size="0.0375 0.005" pos="0 0 0.005" material="rq_grey"/>
      <geom class="2f85_visual" size="0.033 0.045 0.045" pos="0 0 0.055"/>
      <geom class="2f85_visual" type="cylinder" size="0.020 0.046" pos="0 0 0.07" quat="0.7071068 0.7071068 0 0" material="rq_grey"/>
      <geom class="2f85_collision" size="0.035 0.050 0.045" pos="0 0 0.055" mass="0.6"/>
      <!-- D435 housing: 90 x 25 x 25 mm (RealSense D435 datasheet), beside the palm -->
      <geom class="2f85_visual" size="0.0125 0.045 0.0125" pos="0.0555 0 0.045" material="d435"/>
      <geom class="2f85_visual" type="cylinder" size="0.006 0.001" pos="0.0555 0.0 0.0576" material="lens"/>
      <geom class="2f85_collision" size="0.0135 0.046 0.0135" pos="0.0555 0 0.045" mass="0.125"/>
      <!-- vertical FOV 2 atan(240 / 615) = 42.65 deg: the D435 colour stream at 640x480 (fx = fy ~ 615 px) -->
      <camera name="wrist_cam" pos="0.0555 0 0.058" xyaxes="0 1 0 1 0 0" fovy="42.65"/>
      <site name="wrist_cam" pos="0.0555 0 0.058" xyaxes="0 1 0 1 0 0" size="0.003" rgba="0 0 1 0" group="4"/>
      <body name="left_finger">
        <joint name="left_finger_joint" axis="0 -1 0"/>
        <geom class="2f85_visual" size="0.011 0.005 0.030" pos="0 0.0525 0.130"/>
        <geom class="2f85_visual" size="0.011 0.003 0.019" pos="0 0.0455 0.141" material="rq_pad"/>
        <geom class="2f85_collision" size="0.011 0.002 0.030" pos="0 0.0505 0.130" mass="0.05"/>
        <geom name="left_pad" class="2f85_pad" size="0.011 0.003 0.019" pos="0 0.0455 0.141" mass="0.05"/>
      </body>
      <body name="right_finger">
        <joint name="right_finger_joint" axis="0 1 0"/>
        <geom class="2f85_visual" size="0.011 0.005 0.030" pos="0 -0.0525 0.130"/>
        <geom class="2f85_visual" size="0.011 0.003 0.019" pos="0 -0.0455 0.141" material="rq_pad"/>
        <geom class="2f85_collision" size="0.011 0.002 0.030" pos="0 -0.0505 0.130" mass="0.05"/>
        <geom name="right_pad" class="2f85_pad" size="0.011 0.003 0.019" pos="0 -0.0455 0.141" mass="0.05"/>
      </body>
      <!-- TCP: centre of the fingertip ends; site x = approach, y = closing (GraspNet grasp frame) -->
      <site name="tcp" pos="0 0 0.160" xyaxes="0 0 1 0 1 0" size="0.004" rgba="0 1 0 0" group="4"/>
    </body>
  </worldbody>

  <contact>
    <!-- closing on nothing, the pads meet; the joint limits stop them, contact adds nothing -->
    <exclude body1="left_finger" body2="right_finger"/>
  </contact>

  <tendon>
    <fixed name="split">
      <joint joint="left_finger_joint" coef="1"/>
      <joint joint="right_finger_joint" coef="1"/>
    </fixed>
  </tendon>

  <equality>
    <joint joint1="left_finger_joint" joint2="right_finger_joint" solref="0.005 1"/>
  </equality>

  <actuator>
    <!-- ctrl = total finger travel [m] (0 open, 0.085 closed); grip force bounded at 100 N
         (datasheet range 20-235 N; 100 N held best in mujoco_grasping.md). The executor
         ramps ctrl at the closing speed (datasheet 20-150 mm/s). -->
    <position name="fingers" tendon="split" ctrlrange="0 0.085" kp="10000" dampratio="1" forcerange="-100 100"/>
  </actuator>
</mujoco>
