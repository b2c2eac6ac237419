<!--
  The grare-sim bin-picking cell: a table with the UR3 mount at the world
  origin, a grasping bin and a separate placement bin (the paper's "separate
  grasping and placement regions"). The robot and the objects are attached
  by grare_sim.sim.scene with MjSpec. Table top is z = 0.
-->
<mujoco model="grare_cell">
  <compiler angle="radian" autolimits="true"/>
  <!-- contact settings measured in shared/reference/mujoco_grasping.md. Sleeping (MuJoCo's
       islands): still objects leave the pipeline until an awake tree (the robot, whose actuators
       keep it awake) or a woken object touches their island; sleep_tolerance is MuJoCo 4.0's
       default, 1 mm/s (rotations scaled by the geoms' size): settled paper10 piles sleep within
       10-34 steps at it and not within 2 s at 0.1 or 0.3 mm/s (contact jitter), and a slowly
       sliding object sleeps only once it has stopped (benchmarks/bench_loop.py, README Deviations) -->
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10" noslip_iterations="3"
          sleep_tolerance="0.001">
    <flag sleep="enable"/>
  </option>
  <size memory="64M"/>
  <statistic center="0.15 0.1 0.15" extent="0.8"/>

  <visual>
    <global offwidth="640" offheight="480" azimuth="150" elevation="-30"/>
    <!-- no shadows, no multisampling: ~27 ms 640x480 frames on the CPU -->
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
    <map znear="0.01" zfar="5"/>
  </visual>

  <default>
    <default class="cell_visual">
      <geom type="box" contype="0" conaffinity="0" group="2" density="0"/>
    </default>
    <default class="cell_collision">
      <geom type="box" group="3" contype="1" conaffinity="1" condim="3" friction="0.6 0.005 0.0001" rgba="0.5 0.5 0.9 0.3"/>
    </default>
  </default>

  <asset>
    <texture name="floor_tex" type="2d" builtin="checker" rgb1="0.30 0.32 0.34" rgb2="0.26 0.28 0.30" width="256" height="256"/>
    <material name="floor" texture="floor_tex" texrepeat="8 8"/>
    <material name="table" rgba="0.78 0.74 0.68 1"/>
    <material name="grasp_bin" rgba="0.20 0.42 0.70 1"/>
    <material name="place_bin" rgba="0.22 0.60 0.35 1"/>
  </asset>

  <worldbody>
    <light name="top" pos="0.2 0.1 1.6" dir="0 0 -1" diffuse="0.6 0.6 0.6" castshadow="false"/>
    <light name="side" pos="-0.8 -0.8 1.2" dir="0.5 0.5 -0.6" diffuse="0.3 0.3 0.3" castshadow="false"/>
    <geom name="floor" type="plane" size="2 2 0.05" pos="0 0 -0.75" material="floor" group="2"/>

    <body name="table">
      <geom class="cell_visual" size="0.45 0.45 0.02" pos="0.12 0.12 -0.02" material="table"/>
      <geom name="table_top" class="cell_collision" size="0.45 0.45 0.02" pos="0.12 0.12 -0.02"/>
      <geom class="cell_visual" type="cylinder" size="0.03 0.365" pos="0.12 0.12 -0.405" material="table"/>
    </body>

    <!-- grasping bin: a picking tray. Floor 0.20 x 0.24 m (top at z = 0.01), four walls
         flared 45 degrees outward, rising 45 mm to an opening of 0.29 x 0.33 m. Flared, low
         walls let objects slide off the walls back onto the floor and leave the 2F-85's
         fingers room beside objects resting against a wall (vertical 80 mm walls trapped
         objects in corners where no top-down grasp fits; paper: a flat grasping region).
         Each wall is an 8 mm plank whose inner face runs from (0.095, 0.005) to (0.145, 0.055)
         in its own section, i.e. through the floor edge at (0.10, 0.01). -->
    <body name="grasp_bin" pos="0.27 0 0">
      <site name="grasp_bin" pos="0 0 0.01" type="box" size="0.10 0.12 0.04" rgba="0 0 1 0" group="4"/>
      <geom class="cell_visual" size="0.108 0.128 0.005" pos="0 0 0.005" material="grasp_bin"/>
      <geom class="cell_visual" size="0.03536 0.170 0.004" pos="0.122828 0 0.027172" euler="0 -0.785398 0" material="grasp_bin"/>
      <geom class="cell_visual" size="0.03536 0.170 0.004" pos="-0.122828 0 0.027172" euler="0 0.785398 0" material="grasp_bin"/>
      <geom class="cell_visual" size="0.150 0.03536 0.004" pos="0 0.142828 0.027172" euler="0.785398 0 0" material="grasp_bin"/>
      <geom class="cell_visual" size="0.150 0.03536 0.004" pos="0 -0.142828 0.027172" euler="-0.785398 0 0" material="grasp_bin"/>
      <geom name="grasp_bin_floor" class="cell_collision" size="0.108 0.128 0.005" pos="0 0 0.005"/>
      <geom name="grasp_bin_wall_px" class="cell_collision" size="0.03536 0.170 0.004" pos="0.122828 0 0.027172" euler="0 -0.785398 0"/>
      <geom name="grasp_bin_wall_nx" class="cell_collision" size="0.03536 0.170 0.004" pos="-0.122828 0 0.027172" euler="0 0.785398 0"/>
      <geom name="grasp_bin_wall_py" class="cell_collision" size="0.150 0.03536 0.004" pos="0 0.142828 0.027172" euler="0.785398 0 0"/>
      <geom name="grasp_bin_wall_ny" class="cell_collision" size="0.150 0.03536 0.004" pos="0 -0.142828 0.027172" euler="-0.785398 0 0"/>
    </body>

    <!-- placement bin: inner 0.24 x 0.24 m (the longest objects, ~0.21 m, lie flat in it), walls 0.06 m high -->
    <body name="place_bin" pos="-0.02 0.30 0">
      <site name="place_bin" pos="0 0 0.01" type="box" size="0.12 0.12 0.03" rgba="0 1 0 0" group="4"/>
      <geom class="cell_visual" size="0.128 0.128 0.005" pos="0 0 0.005" material="place_bin"/>
      <geom class="cell_visual" size="0.004 0.128 0.03" pos="0.124 0 0.04" material="place_bin"/>
      <geom class="cell_visual" size="0.004 0.128 0.03" pos="-0.124 0 0.04" material="place_bin"/>
      <geom class="cell_visual" size="0.12 0.004 0.03" pos="0 0.124 0.04" material="place_bin"/>
      <geom class="cell_visual" size="0.12 0.004 0.03" pos="0 -0.124 0.04" material="place_bin"/>
      <geom name="place_bin_floor" class="cell_collision" size="0.128 0.128 0.005" pos="0 0 0.005"/>
      <geom name="place_bin_wall_px" class="cell_collision" size="0.004 0.128 0.03" pos="0.124 0 0.04"/>
      <geom name="place_bin_wall_nx" class="cell_collision" size="0.004 0.128 0.03" pos="-0.124 0 0.04"/>
      <geom name="place_bin_wall_py" class="cell_collision" size="0.12 0.004 0.03" pos="0 0.124 0.04"/>
      <geom name="place_bin_wall_ny" class="cell_collision" size="0.12 0.004 0.03" pos="0 -0.124 0.04"/>
    </body>

    <site name="robot_mount" pos="0 0 0" size="0.001" group="4"/>
  </worldbody>
</mujoco>
