"""Offline frames from a suite's scenes: render, detect, label (for eval and datasets).

Frame f of a run over a suite uses scene ``1 + f % num_scenes`` (so every
scene is visited before any is revisited) and view ``f // num_scenes``. View
0 is the exact observation pose; later views jitter the arm joints a little
(a few cm and degrees of camera motion), as GraspNet records many views per
scene. Frames are rendered with the arm placed kinematically: no physics runs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from grare_sim.robots import get_robot
from grare_sim.sim import cell as cellmod

if TYPE_CHECKING:
    from grare_sim.sim.camera import WristCamera
    from grare_sim.sim.scene import Scene
    from grare_sim.types import GraspCandidates, GraspLabels, RGBDFrame

# Per-joint view jitter [rad]: a few cm / degrees of camera motion at the observe pose.
VIEW_JITTER = np.array([0.06, 0.05, 0.05, 0.08, 0.08, 0.4])


@dataclass
class LabelledFrame:
    suite: str
    scene_index: int
    scene_seed: int
    view: int
    difficulty: str
    frame: RGBDFrame
    candidates: GraspCandidates
    labels: GraspLabels
    object_points: tuple  # ((N, 3) points in the camera frame, (N,) object index)
    class_index: np.ndarray  # (n_objects,) object-library class of each scene object
    timings: dict
    label_modes: dict | None = None  # mode ("pad", "graspnet") -> GraspLabels; ``labels`` is the first mode's


def frame_slots(num_scenes: int, frames: int) -> list[tuple[int, int]]:
    """(scene index, view) for frames 0..frames-1."""
    return [(1 + f % num_scenes, f // num_scenes) for f in range(frames)]


class FrameSource:
    """Renders labelled frames of one suite, keeping the current scene built.

    Args:
        suite: suite name.
        seed: base seed of the scenes and of the depth noise.
        detector: detector object (``detect(frame)``).
        depth_noise: apply the D435 noise model.
        label_modes: label modes to compute (``grare_sim.labels.LABEL_MODES``); ``labels`` is the first.
        spec: the robot (default: the registered UR3 + 2F-85).
    """

    def __init__(self, suite: str, seed: int, detector, depth_noise: bool = True, label_modes=("pad",),
                 spec=None):
        from grare_sim.labels import check_label_mode
        from grare_sim.sim.suites import load_suite

        self.spec = get_robot(spec)
        self.label_modes = tuple(check_label_mode(m) for m in label_modes)
        self.suite = load_suite(suite)
        self.seed = int(seed)
        self.detector = detector
        self.depth_noise = depth_noise
        self._scene: Scene | None = None
        self._camera: WristCamera | None = None
        self._data: Any = None  # mujoco.MjData of the current scene

    def _load(self, index: int):
        from grare_sim.sim.camera import DepthNoise, WristCamera
        from grare_sim.sim.scene import build_scene
        from grare_sim.sim.suites import recipe

        if self._scene is not None and self._scene.recipe.index == index:
            return
        if self._camera is not None:
            self._camera.close()
        self._scene = build_scene(recipe(self.suite.name, index, self.seed), robot=self.spec)
        self._data = self._scene.make_data()
        self._camera = WristCamera(self._scene.model, self.spec.camera, self._scene.geom_to_object,
                                   noise=DepthNoise() if self.depth_noise else None,
                                   workspace=cellmod.grasp_workspace(spec=self.spec))

    @property
    def scene(self):
        """The scene of the last frame :meth:`get` returned (None before the first)."""
        return self._scene

    def get(self, index: int, view: int) -> LabelledFrame:
        import mujoco

        from grare_sim.detectors.base import detect_checked
        from grare_sim.labels.labeler import label_grasps

        self._load(index)
        scene, data = self._scene, self._data
        assert scene is not None and self._camera is not None  # _load built them
        rng = np.random.default_rng([self.seed, index, view, 17])
        q = self.spec.observe_q + (rng.uniform(-1, 1, 6) * VIEW_JITTER if view > 0 else 0.0)
        model = scene.model
        data.qpos[:] = scene.qpos0
        for j, qj in zip(self.spec.arm_joints, q):
            data.qpos[model.joint(j).qposadr[0]] = qj
        mujoco.mj_forward(model, data)
        timings = {}
        t = time.perf_counter()
        frame = self._camera.render(data, rng=rng)
        timings["render"] = time.perf_counter() - t
        cands, _, timings["detect"] = detect_checked(self.detector, frame, gripper=self.spec.gripper)
        geometry = scene.geometry(data)
        modes = {}
        for mode in self.label_modes:
            t = time.perf_counter()
            if mode == "pad":
                modes[mode] = label_grasps(cands, frame.T_world_cam, geometry, gripper=self.spec.gripper)
            else:
                from grare_sim.labels.graspnet import label_graspnet, scene_from_sim

                modes[mode] = label_graspnet(cands, scene_from_sim(scene, data, frame.T_world_cam))
            timings["label" if mode == self.label_modes[0] else f"label_{mode}"] = time.perf_counter() - t
        labels = modes[self.label_modes[0]]
        T_cw = np.linalg.inv(frame.T_world_cam)
        pts, ids = [], []
        for i, mesh in geometry.object_meshes.items():
            pts.append(mesh.vertices @ T_cw[:3, :3].T + T_cw[:3, 3])
            ids.append(np.full(len(mesh.vertices), i))
        object_points = (np.concatenate(pts), np.concatenate(ids)) if pts else (np.zeros((0, 3)), np.zeros(0, int))
        classes = np.array([a.class_index for a in scene.assets], dtype=np.int64)
        return LabelledFrame(self.suite.name, index, self.seed, view, scene.recipe.difficulty, frame, cands, labels,
                             object_points, classes, timings, modes)

    def close(self):
        if self._camera is not None:
            self._camera.close()
