"""Record one bin-picking episode to a Rerun ``.rrd`` file.

Every :class:`EpisodeRecorder` owns its own :class:`rerun.RecordingStream`
with a file sink, never the global stream: several episodes (threads or
processes) can record side by side, and nothing connects to a viewer or the
network. Two timelines index the data:

* ``cycle`` (sequence): camera images, cloud, grasp candidates, outcomes.
* ``sim_time`` (duration, s): object and robot-link poses.

Physics samples are stamped with the current cycle too, and per-cycle rows
with the latest sim time, so both timelines navigate the whole episode: on
``cycle`` a step shows the state at the end of that cycle, on ``sim_time``
the motion inside it.

Entity paths (under ``root``, '' for a single episode)::

    world/cell/<body>            static Mesh3D of 'table', 'grasp_bin', 'place_bin' (world frame)
    world/robot/<link>           static Mesh3D of a UR3 / 2F-85 link's visual geoms; Transform3D over sim_time
    world/objects/obj<i>         static Mesh3D; its Transform3D over sim_time
    world/camera                 Transform3D (T_world_cam) + Pinhole (the D435's intrinsics)
    world/camera/rgb, depth, segmentation   the images, drawn in 3-D on the camera's image plane
    world/cloud                  Points3D, world frame, rgb-coloured
    world/candidates/<order>     LineStrips3D, top-50 gripper outlines, red -> green by score
    world/selected               LineStrips3D, the executed grasp (thick, blue)
    log/observation, log/attempt TextLog
    metrics/success, metrics/gsr_running, metrics/latency   Scalars

The default blueprint (:mod:`grare_sim.viz.blueprint`) travels in the file.
"""

from __future__ import annotations

import uuid
from pathlib import Path

import numpy as np

from grare_sim.sim.cell import STATIC_BODIES
from grare_sim.sim.robot import ROBOT_PREFIX
from grare_sim.sim.scene import PALETTE  # same colours as the MuJoCo renders
from grare_sim.viz.geometry import body_visual_mesh, gripper_outlines, score_colors
from grare_sim.errors import OrderError

APPLICATION_ID = "grare-sim"
TOP_K = 50  # candidates drawn per order
PHYSICS_BATCH = 256  # physics samples buffered per send_columns
JPEG_QUALITY = 90
CLOUD_STRIDE = 3  # pixel stride of the logged point cloud (640x480 -> <= 34k points)


def object_color(i: int) -> np.ndarray:
    """RGBA uint8 colour of object ``i``."""
    return np.append((PALETTE[i % len(PALETTE)] * 255).astype(np.uint8), 255).astype(np.uint8)


class EpisodeRecorder:
    """Write one episode to ``path`` (an .rrd file) through a private Rerun stream.

    Args:
        path: output .rrd file (parent folders are created).
        scene: optional :class:`grare_sim.sim.scene.Scene`; when given the
            static cell, the robot links and the objects are logged at once
            (see :meth:`log_static`).
        model: MjModel (defaults to ``scene.model``).
        recording_id: Rerun recording id (default: file stem + random suffix,
            so re-recorded files never merge in the viewer).
        root: entity path prefix ('' = the root).
        blueprint: send the default layout with the file.
    """

    def __init__(self, path, scene=None, model=None, *, recording_id: str | None = None, root: str = "",
                 blueprint: bool = True):
        import rerun as rr  # lazily: runs without --rerun never load the SDK

        from grare_sim.viz.blueprint import episode_blueprint

        self._rr = rr
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.root = root.strip("/")
        rid = recording_id or f"{self.path.stem}-{uuid.uuid4().hex[:8]}"
        # Not the global/thread-default stream: independent recorders must not interfere.
        self.stream = rr.RecordingStream(APPLICATION_ID, recording_id=rid)
        self.stream.save(self.path, default_blueprint=episode_blueprint([self.root]) if blueprint else None)
        self._closed = False
        self._body_ids: np.ndarray | None = None  # object bodies, from the scene or 'obj<i>' names
        self._gripper = None  # the scene's robot's hand (None: the default robot's)
        self._links: list | None = None  # (body id, entity path) of robot links with visual geoms
        self._samples: list = []  # buffered physics samples, see log_physics
        self._cycle: int | None = None  # current cycle, stamped on buffered physics samples
        self._sim_time: float | None = None  # latest physics sample time
        self._executed = 0
        self._successes = 0
        if scene is not None or model is not None:
            self.log_static(scene, model)

    def _e(self, sub: str) -> str:
        return f"{self.root}/{sub}" if self.root else sub

    # --- static cell ------------------------------------------------------
    def log_static(self, scene=None, model=None, data=None) -> None:
        """Log the cell, the robot links' meshes and the object meshes once, as static data.

        Meshes go in their body frame; only their Transform3D is logged later
        (:meth:`log_physics`), so a mesh is stored once per file. Transforms
        are never static here: static data would shadow every later pose. The
        cell does not move, so its meshes are baked into world coordinates.

        Args:
            scene: Scene-like object with ``assets`` (``visual_mesh()``) and
                ``body_ids`` (and ``make_data()`` for the initial poses).
            model: MjModel (defaults to ``scene.model``).
            data: MjData for the cell and the initial poses; default
                ``scene.make_data()`` (a fresh copy: the episode's own data is
                never touched), else a fresh MjData after ``mj_forward``.
        """
        import mujoco

        rr, s = self._rr, self.stream
        model = model if model is not None else getattr(scene, "model", None)
        if scene is not None:
            self._gripper = getattr(getattr(scene, "robot", None), "gripper", None)
            self._body_ids = np.asarray(scene.body_ids, dtype=np.int64)
            for i, asset in enumerate(scene.assets):
                mesh = asset.visual_mesh()
                s.log(self._e(f"world/objects/obj{i}"), rr.Mesh3D(
                    vertex_positions=np.asarray(mesh.vertices, np.float32),
                    triangle_indices=np.asarray(mesh.faces, np.uint32),
                    vertex_normals=np.asarray(mesh.vertex_normals, np.float32),
                    albedo_factor=object_color(i)), static=True)
            # segmentation class i+1 = object i; 0 = background (ids are shifted by one)
            infos = [rr.AnnotationInfo(id=0, label="background", color=(0, 0, 0, 0))]
            infos += [rr.AnnotationInfo(id=i + 1, label=f"obj{i}", color=tuple(object_color(i)[:3].tolist()))
                      for i in range(len(scene.assets))]
            s.log(self._e("world/camera/segmentation"), rr.AnnotationContext(infos), static=True)
        if model is None:
            return
        first = data
        if first is None:
            first = scene.make_data() if hasattr(scene, "make_data") else mujoco.MjData(model)
            if not hasattr(scene, "make_data"):
                mujoco.mj_forward(model, first)
        for name in STATIC_BODIES:
            b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
            if b < 0:
                continue  # a reduced test cell may lack some bodies
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = first.xmat[b].reshape(3, 3), first.xpos[b]
            mesh = body_visual_mesh(model, b, T)
            if mesh is not None:
                s.log(self._e(f"world/cell/{name}"), self._mesh(mesh), static=True)
        self._init_physics(model)
        self.log_physics(first, float(first.time), model=model)  # the pose before the first motion

    def _mesh(self, m: dict):
        return self._rr.Mesh3D(vertex_positions=m["positions"], triangle_indices=m["triangles"],
                               vertex_normals=m["normals"], vertex_colors=m["colors"])

    # --- per cycle --------------------------------------------------------
    def log_observation(self, cycle: int, obs, scores_by_order: dict) -> None:
        """Log one observation: images, pinhole, cloud and the top candidates of each order.

        Args:
            cycle: value on the ``cycle`` timeline.
            obs: :class:`grare_sim.loop.Observation`.
            scores_by_order: order name -> (K,) scores over ``obs.candidates``
                (higher = tried first).
        """
        rr, s, e = self._rr, self.stream, self._e
        self._set_cycle(cycle)
        f = obs.frame
        h, w = f.depth.shape
        T = np.asarray(f.T_world_cam, np.float64)
        # camera frame x right, y down, z forward (RDF): the pinhole's default convention
        s.log(e("world/camera"), rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]),
              rr.Pinhole(image_from_camera=f.intrinsics, resolution=[w, h], image_plane_distance=0.12))
        # JPEG colour, millimetre uint16 depth (what a D435 streams) and uint8 classes keep a cycle
        # near 1 MB instead of 2.7, so recordings load fast in the (web) viewer
        s.log(e("world/camera/rgb"), rr.Image(f.rgb).compress(jpeg_quality=JPEG_QUALITY))
        depth_mm = np.clip(np.nan_to_num(np.asarray(f.depth) * 1000.0, nan=0.0), 0, 65535).round()
        s.log(e("world/camera/depth"), rr.DepthImage(depth_mm.astype(np.uint16), meter=1000.0))
        if f.segmentation is not None:
            seg = np.asarray(f.segmentation) + 1
            s.log(e("world/camera/segmentation"),
                  rr.SegmentationImage(seg.astype(np.uint8 if seg.max(initial=0) < 256 else np.uint16), opacity=0.35))
        pts, pix = f.point_cloud(stride=CLOUD_STRIDE)
        s.log(e("world/cloud"), rr.Points3D(pts @ T[:3, :3].T + T[:3, 3], colors=f.rgb[pix[:, 0], pix[:, 1]],
                                             radii=0.0015))
        cands = obs.candidates
        for name, scores in scores_by_order.items():
            scores = np.asarray(scores, np.float64)
            if len(scores) != len(cands):
                raise OrderError(f"order {name!r}: {len(scores)} scores for {len(cands)} candidates")
            top = np.argsort(-scores, kind="stable")[:TOP_K]
            s.log(e(f"world/candidates/{name}"), rr.LineStrips3D(
                gripper_outlines(cands, T, top, gripper=self._gripper), colors=score_colors(scores[top]), radii=0.0006))
        s.log(e("world/selected"), rr.Clear(recursive=False))  # last cycle's pick is not in this frame
        s.log(e("log/observation"), rr.TextLog(
            f"cycle {cycle}: {len(cands)} candidates, objects in bin {list(obs.objects_in_bin)}; "
            f"top {min(TOP_K, len(cands))} drawn for {', '.join(scores_by_order) or 'no order'}", level="INFO"))

    def _set_cycle(self, cycle: int) -> None:
        # Physics sampled so far belongs to the previous cycle: send it before the cycle changes.
        self._flush_physics()
        self._cycle = int(cycle)
        self.stream.set_time("cycle", sequence=self._cycle)
        if self._sim_time is not None:  # so per-cycle rows also sit on the sim_time timeline
            self.stream.set_time("sim_time", duration=self._sim_time)

    def log_selected(self, cycle: int, obs, slot: int, order: str = "") -> None:
        """Highlight the executed candidate ``slot`` (cleared when ``slot`` < 0)."""
        rr, s = self._rr, self.stream
        self._set_cycle(cycle)
        if slot < 0:
            s.log(self._e("world/selected"), rr.Clear(recursive=False))
            return
        s.log(self._e("world/selected"), rr.LineStrips3D(
            gripper_outlines(obs.candidates, obs.frame.T_world_cam, [slot], gripper=self._gripper),
            colors=(40, 140, 255, 255),
            radii=0.0025, labels=[f"executed: {order} slot {slot}".strip()], show_labels=True))

    # --- physics ------------------------------------------------------------
    def _init_physics(self, model) -> None:
        import mujoco

        if self._links is not None:
            return
        if self._body_ids is None:
            ids: list[int] = []
            while (b := mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"obj{len(ids)}")) >= 0:
                ids.append(b)  # scene naming: obj0, obj1, ...
            self._body_ids = np.array(ids, np.int64)
        self._links = []
        for b in range(model.nbody):
            name = model.body(b).name or ""
            if not name.startswith(ROBOT_PREFIX):
                continue
            mesh = body_visual_mesh(model, b)
            if mesh is None:
                continue
            # flat entity names: each link's pose is logged in the world frame, not relative to a parent
            path = self._e(f"world/robot/{name[len(ROBOT_PREFIX):].replace('/', '_')}")
            self.stream.log(path, self._mesh(mesh), static=True)
            self._links.append((b, path))

    def log_physics(self, data, sim_time: float | None = None, model=None) -> None:
        """Sample object and robot-link poses at ``sim_time`` (default ``data.time``).

        Cheap enough for an Executor ``on_step`` callback (every ~25 physics
        steps): a call only copies a few arrays; samples are sent in columns
        (one ``send_columns`` per entity) every PHYSICS_BATCH samples and
        before any per-cycle logging, which costs ~15 us per sample instead of
        ~0.1 ms per entity and sample with ``log``.
        """
        if self._links is None:
            self._init_physics(model if model is not None else data.model)
        # _init_physics has set both (no check here: this runs every ~25 physics steps)
        ids = self._body_ids.tolist() + [b for b, _ in self._links]  # type: ignore[union-attr]
        self._sim_time = float(data.time if sim_time is None else sim_time)
        self._samples.append((self._sim_time, data.xpos[ids].copy(), data.xmat[ids].copy()))
        if len(self._samples) >= PHYSICS_BATCH:
            self._flush_physics()

    def _flush_physics(self) -> None:
        if not self._samples:
            return
        rr, s = self._rr, self.stream
        times, pos_t, mat_t = zip(*self._samples)
        self._samples = []
        n = len(times)
        index = [rr.TimeColumn("sim_time", duration=np.array(times))]
        # samples before the first observation belong to cycle 0 (the initial state)
        index.append(rr.TimeColumn("cycle", sequence=np.full(n, self._cycle if self._cycle is not None else 0)))
        pos, mat = np.stack(pos_t), np.stack(mat_t)
        # samples exist only once log_physics ran _init_physics, which set both
        paths = ([self._e(f"world/objects/obj{i}") for i in range(len(self._body_ids))]  # type: ignore[arg-type]
                 + [p for _, p in self._links])  # type: ignore[union-attr]
        for k, path in enumerate(paths):
            s.send_columns(path, indexes=index, columns=rr.Transform3D.columns(
                translation=pos[:, k], mat3x3=mat[:, k].reshape(n, 3, 3)))

    # --- outcome ----------------------------------------------------------
    def log_attempt(self, cycle: int, record) -> None:
        """Log an :class:`grare_sim.loop.AttemptRecord` as text and scalars.

        ``metrics/gsr_running`` is the episode's GSR so far in percent over
        executed attempts (as :func:`grare_sim.metrics.closed_loop.summarize`);
        ``metrics/latency`` is the paper's LAT, detect + order seconds.
        """
        rr, s, e = self._rr, self.stream, self._e
        self._set_cycle(cycle)
        ok = record.outcome == "success"
        if record.executed_slot >= 0:
            self._executed += 1
            self._successes += int(ok)
        t = record.timings
        times = ", ".join(f"{k} {v:.3f}s" for k, v in t.items())
        s.log(e("log/attempt"), rr.TextLog(
            f"cycle {record.cycle}: {record.outcome} | slot {record.executed_slot} rank detector "
            f"{record.rank_detector} order {record.rank_order} | object {record.object} | "
            f"{record.num_candidates} candidates, {record.num_filtered} filtered, {len(record.skipped)} skipped, "
            f"{record.plans} plans ({record.failed_plans} failed) | {times}", level="INFO" if ok else "WARN"))
        s.log(e("metrics/success"), rr.Scalars(float(ok)))
        if self._executed:
            s.log(e("metrics/gsr_running"), rr.Scalars(100.0 * self._successes / self._executed))
        s.log(e("metrics/latency"), rr.Scalars(float(t.get("detect", 0.0) + t.get("order", 0.0))))

    def close(self) -> None:
        """Flush and finish the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._flush_physics()
        self.stream.flush()
        # Disconnecting swaps the file sink for a buffer, which finalises the .rrd (footer written).
        self.stream.disconnect()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class NullRecorder:
    """Same interface as :class:`EpisodeRecorder`, doing nothing (recording off)."""

    path = None

    def __init__(self, *args, **kwargs):
        pass

    def log_static(self, *args, **kwargs) -> None:
        pass

    def log_observation(self, *args, **kwargs) -> None:
        pass

    def log_selected(self, *args, **kwargs) -> None:
        pass

    def log_physics(self, *args, **kwargs) -> None:
        pass

    def log_attempt(self, *args, **kwargs) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        pass


def make_recorder(path=None, scene=None, model=None, **kwargs):
    """An :class:`EpisodeRecorder` writing ``path``, or a :class:`NullRecorder` when ``path`` is None."""
    if path is None:
        return NullRecorder()
    return EpisodeRecorder(path, scene=scene, model=model, **kwargs)
