"""Overview renders of a scene (external camera + wrist camera) for people to look at."""

from __future__ import annotations

import numpy as np

from grare_sim.sim import robot


def overview_image(model, data, width: int = 640, height: int = 480) -> np.ndarray:
    """RGB view of the whole cell from a free camera."""
    import mujoco

    r = mujoco.Renderer(model, height, width)
    cam = mujoco.MjvCamera()
    cam.lookat[:] = [0.15, 0.08, 0.12]
    cam.distance, cam.azimuth, cam.elevation = 1.1, 205.0, -35.0
    opt = mujoco.MjvOption()
    opt.geomgroup[:] = [0, 0, 1, 0, 0, 0]
    r.update_scene(data, camera=cam, scene_option=opt)
    img = r.render().copy()
    r.close()
    return img


def render_scene_png(scene, path: str) -> None:
    """Write overview | wrist RGB | wrist depth side by side."""
    import cv2

    from grare_sim.sim.camera import WristCamera

    data = scene.make_data()
    cam = WristCamera(scene.model, robot.CAMERA, scene.geom_to_object)
    frame = cam.render(data)
    cam.close()
    d = frame.depth
    valid = d > 0
    lo, hi = (np.percentile(d[valid], [1, 99]) if valid.any() else (0.0, 1.0))
    depth_u8 = (255 * np.clip((d - lo) / max(hi - lo, 1e-6), 0, 1)).astype(np.uint8)
    depth_rgb = cv2.applyColorMap(depth_u8, cv2.COLORMAP_VIRIDIS)[..., ::-1]
    img = np.concatenate([overview_image(scene.model, data), frame.rgb, depth_rgb], axis=1)
    cv2.imwrite(path, img[..., ::-1])
