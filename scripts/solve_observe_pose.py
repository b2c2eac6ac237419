"""Solve the `observe` keyframe once with mink: the wrist camera 0.40 m above
the grasping-bin floor, optical axis straight down, image rows along world x.

Prints the joint vector to freeze in grare_sim/sim/robot.py (OBSERVE_Q).
"""

import mink
import mujoco
import numpy as np

from grare_sim.sim import robot
from grare_sim.sim.cell import cell_spec

spec = cell_spec()
model = spec.compile()
data = mujoco.MjData(model)
bin_site = model.site("grasp_bin")
mujoco.mj_forward(model, data)
floor = data.site_xpos[bin_site.id].copy()

config = mink.Configuration(model)
start = np.array([0.0, -2.0, -1.5, -1.2, 1.57, 0.0])  # elbow-up, tool-down seed
config.update(np.concatenate([start, [0, 0]]))
# MuJoCo camera axes: looks along -z, image up = +y. Down-looking: z_cam = +z_world.
x_cam = np.array([0.0, -1.0, 0.0])  # image right = world -y
z_cam = np.array([0.0, 0.0, 1.0])
y_cam = np.cross(z_cam, x_cam)
R = np.stack([x_cam, y_cam, z_cam], axis=1)
target = mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(R), floor + [0, 0, 0.40])
task = mink.FrameTask(robot.CAMERA, "site", position_cost=1.0, orientation_cost=1.0)
task.set_target(target)
posture = mink.PostureTask(model, cost=1e-4)
posture.set_target(np.concatenate([start, [0, 0]]))
limits = [mink.ConfigurationLimit(model)]
for _ in range(600):
    vel = mink.solve_ik(config, [task, posture], 0.02, "daqp", damping=1e-4, limits=limits)
    config.integrate_inplace(vel, 0.02)
err = task.compute_error(config)
print("error", np.linalg.norm(err[:3]), np.linalg.norm(err[3:]))
print("OBSERVE_Q =", np.array2string(config.q[:6], precision=6, separator=", "))
