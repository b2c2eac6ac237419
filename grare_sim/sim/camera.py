"""D435-like wrist camera: RGB, metric depth, object segmentation, noise model."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grare_sim.sim import forksafe
from grare_sim.types import RGBDFrame
from grare_sim.errors import InputError

WIDTH, HEIGHT = 640, 480
# MuJoCo camera axes (x right, y up, looking along -z) -> OpenCV (x right, y down, z forward).
MJ_TO_CV = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True, kw_only=True)
class DepthNoise:
    """Stereo-depth noise in the style of the D435.

    Axial noise grows with the square of the distance, as for any stereo
    camera: sigma(z) = subpixel * z^2 / (f_depth * baseline). Pixels at depth
    discontinuities drop out (return 0) with ``edge_dropout`` probability.

    Attributes:
        subpixel: disparity RMS error [px] (Intel D435 tuning guide: ~0.08).
        focal_depth_px: depth-imager focal length [px] (848 px wide, 87 deg HFOV).
        baseline: stereo baseline [m] (D435 datasheet: 50 mm).
        edge_jump: depth step between neighbours that marks an edge [m].
        edge_dropout: probability that an edge pixel returns no depth.
        random_dropout: probability that any pixel returns no depth.
    """

    subpixel: float = 0.08
    focal_depth_px: float = 424.0 / np.tan(np.deg2rad(87.0 / 2))
    baseline: float = 0.050
    edge_jump: float = 0.01
    edge_dropout: float = 0.5
    random_dropout: float = 0.002

    def sigma(self, z: np.ndarray) -> np.ndarray:
        """Axial noise standard deviation [m] at depth z [m]."""
        return self.subpixel * z**2 / (self.focal_depth_px * self.baseline)

    def apply(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Noisy copy of ``depth`` (H, W) float32 [m]; 0 stays 0."""
        valid = depth > 0
        noisy = depth + rng.standard_normal(depth.shape).astype(np.float32) * self.sigma(depth).astype(np.float32)
        pad = np.pad(depth, 1, mode="edge")
        jump = np.zeros(depth.shape, dtype=bool)
        for dr, dc in ((0, 1), (2, 1), (1, 0), (1, 2)):
            jump |= np.abs(pad[dr:dr + depth.shape[0], dc:dc + depth.shape[1]] - depth) > self.edge_jump
        drop = (jump & (rng.random(depth.shape) < self.edge_dropout)) | (rng.random(depth.shape) < self.random_dropout)
        return np.where(valid & ~drop, noisy, 0.0).astype(np.float32)


def intrinsics(model, camera: str, width: int = WIDTH, height: int = HEIGHT) -> np.ndarray:
    """Pinhole K (3, 3) of a MuJoCo camera in OpenCV pixel-index convention."""
    fovy = np.deg2rad(model.cam(camera).fovy[0])
    f = 0.5 * height / np.tan(0.5 * fovy)
    # MuJoCo's principal point is the image centre; pixel (i) has its centre at i + 0.5.
    return np.array([[f, 0.0, width / 2 - 0.5], [0.0, f, height / 2 - 0.5], [0.0, 0.0, 1.0]])


class WristCamera:
    """Offscreen renderer of one MuJoCo camera producing :class:`RGBDFrame`.

    Args:
        model: the compiled MjModel.
        camera: camera name (default: the robot spec's wrist camera).
        object_geoms: geom id -> object id for the segmentation map; all
            other geoms (robot, cell) map to -1.
        noise: depth noise model, or None for exact depth.
        workspace: world (lo, hi) box of the bin interior, passed on in
            ``frame.meta["workspace"]`` for detectors to crop to.
        spec: the robot whose camera is meant when ``camera`` is not given (default: the UR3 + 2F-85).
    """

    def __init__(self, model, camera: str | None = None, object_geoms: dict[int, int] | None = None,
                 noise: DepthNoise | None = None, width: int = WIDTH, height: int = HEIGHT,
                 workspace: tuple | None = None, spec=None):
        import mujoco

        if camera is None:
            from grare_sim.robots import get_robot

            camera = get_robot(spec).camera

        self._mujoco = mujoco
        self.model = model
        self.camera = camera
        self.cam_id = model.cam(camera).id
        self.width, self.height = width, height
        self.noise = noise
        self.workspace = workspace  # world AABB handed to detectors in frame.meta
        self.K = intrinsics(model, camera, width, height)
        self._renderer = mujoco.Renderer(model, height, width)
        forksafe.track(self)  # freed before a fork, rebuilt on the next render
        self._option = mujoco.MjvOption()
        # Render only the visual group (2): collision geoms (3) and sites (4) stay hidden.
        self._option.geomgroup[:] = [0, 0, 1, 0, 0, 0]
        self._option.sitegroup[:] = 0
        lut = np.full(model.ngeom + 1, -1, dtype=np.int32)
        for gid, oid in (object_geoms or {}).items():
            lut[gid] = oid
        self._geom_to_object = lut

    def pose(self, data) -> np.ndarray:
        """T_world_cam (4, 4) with OpenCV camera axes."""
        T = np.eye(4)
        T[:3, :3] = data.cam_xmat[self.cam_id].reshape(3, 3) @ MJ_TO_CV
        T[:3, 3] = data.cam_xpos[self.cam_id]
        return T

    def render(self, data, rng: np.random.Generator | None = None, rgb: bool = True,
               segmentation: bool = True) -> RGBDFrame:
        """Render one frame. ``rng`` seeds the depth noise (required if noise is on)."""
        if self._renderer is None:
            self._renderer = self._mujoco.Renderer(self.model, self.height, self.width)
        r = self._renderer
        r.update_scene(data, camera=self.cam_id, scene_option=self._option)
        color = r.render().copy() if rgb else np.zeros((self.height, self.width, 3), np.uint8)
        r.enable_depth_rendering()
        depth = r.render().astype(np.float32)
        r.disable_depth_rendering()
        depth[depth >= self.model.vis.map.zfar * self.model.stat.extent * 0.99] = 0.0
        if self.noise is not None:
            if rng is None:
                raise InputError("depth noise needs a seeded rng: pass rng=np.random.default_rng(seed)")
            depth = self.noise.apply(depth, rng)
        seg = None
        if segmentation:
            r.enable_segmentation_rendering()
            ids = r.render()
            r.disable_segmentation_rendering()
            # int: an enum compares elementwise in Python
            geom = np.where(ids[..., 1] == int(self._mujoco.mjtObj.mjOBJ_GEOM), ids[..., 0], -1)
            seg = self._geom_to_object[geom]  # -1 indexes the trailing -1
        return RGBDFrame(rgb=color, depth=depth, intrinsics=self.K.copy(), T_world_cam=self.pose(data),
                         segmentation=seg, meta={"workspace": self.workspace} if self.workspace else {})

    def drop_renderer(self) -> None:
        """Free the GL renderer; the next render builds a new one."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    close = drop_renderer
