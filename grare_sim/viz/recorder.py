"""Record one bin-picking episode to a Rerun ``.rrd`` file.

Every :class:`EpisodeRecorder` owns its own :class:`rerun.RecordingStream`
with a file sink, never the global stream: several episodes (threads or
processes) can record side by side, and nothing connects to a viewer or the
network. Two timelines index the data:

* ``cycle`` (sequence): camera images, cloud, grasp candidates, outcomes.
* ``sim_time`` (duration, s): object poses and the robot's stick figure.

Physics samples are stamped with the current cycle too, and per-cycle rows
with the latest sim time, so both timelines navigate the whole episode.

Entity paths::

    world/cell/<body>            static boxes of 'table', 'grasp_bin', 'place_bin'
    world/objects/obj<i>         static Mesh3D; its Transform3D over sim_time
    world/robot/links            LineStrips3D, body -> parent segments of 'ur3/' bodies
    world/robot/bodies           Points3D of those bodies
    world/robot/tcp              Points3D of the 2F-85 TCP site
    world/camera                 Transform3D (T_world_cam) + Pinhole
    world/cloud                  Points3D, world frame, rgb-coloured
    world/candidates/<order>     LineStrips3D, top-50 gripper outlines, red -> green by score
    world/selected               LineStrips3D, the executed grasp (thick)
    camera/rgb, camera/depth, camera/segmentation
    log/observation, log/attempt TextLog
    metrics/success, metrics/gsr_running, metrics/latency   Scalars
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np

from grare_sim import gripper as gspec
from grare_sim.sim.cell import STATIC_BODIES
from grare_sim.sim.robot import ROBOT_PREFIX, TCP_SITE
from grare_sim.sim.scene import PALETTE  # same colours as the MuJoCo renders

APPLICATION_ID = "grare-sim"
TOP_K = 50  # candidates drawn per order
PHYSICS_BATCH = 256  # physics samples buffered per send_columns
CLOUD_STRIDE = 3  # pixel stride of the logged point cloud (640x480 -> <= 34k points)
APPROACH_TAIL = 0.02  # m of approach axis drawn behind the palm line, to show direction
CELL_COLORS = {"table": (170, 160, 140, 255), "grasp_bin": (90, 120, 160, 200), "place_bin": (90, 160, 120, 200)}


def object_color(i: int) -> np.ndarray:
    """RGBA uint8 colour of object ``i``."""
    return np.append((PALETTE[i % len(PALETTE)] * 255).astype(np.uint8), 255).astype(np.uint8)


def score_colors(scores: np.ndarray) -> np.ndarray:
    """(K, 4) uint8 red -> yellow -> green colours of min-max normalised ``scores``."""
    s = np.asarray(scores, dtype=np.float64)
    span = np.ptp(s) if len(s) else 0.0
    u = (s - s.min()) / span if span > 0 else np.ones_like(s)
    rgb = np.stack([np.minimum(1.0, 2.0 * (1.0 - u)), np.minimum(1.0, 2.0 * u), np.zeros_like(u)], axis=1)
    return np.concatenate([(rgb * 255).astype(np.uint8), np.full((len(s), 1), 255, np.uint8)], axis=1)


def gripper_outlines(cands, T_world_cam: np.ndarray, idx=None) -> np.ndarray:
    """Gripper outlines of candidates in the world frame.

    Each grasp is one 7-point strip: approach tail -> palm centre -> left
    finger base -> left fingertip -> back to the left base -> right base ->
    right fingertip (retracing one finger keeps it a single strip, so one
    colour per grasp). The fingertips lie at the TCP ``t + depth * x`` ±
    width/2 along y; the palm line is FINGER_LENGTH behind them.

    Args:
        cands: GraspCandidates in the camera frame.
        T_world_cam: (4, 4) camera pose.
        idx: rows to draw (default all).

    Returns:
        (N, 7, 3) float32 strips.
    """
    idx = np.arange(len(cands)) if idx is None else np.asarray(idx, dtype=np.int64)
    R = cands.rotations[idx]
    x, y = R[:, :, 0], R[:, :, 1]
    tcp = cands.tcp_positions()[idx]
    half = 0.5 * cands.widths[idx, None] * y
    base = tcp - gspec.FINGER_LENGTH * x
    tail = base - APPROACH_TAIL * x
    pts = np.stack([tail, base, base + half, tcp + half, base + half, base - half, tcp - half], axis=1)
    pts = pts @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]
    return pts.astype(np.float32)


class EpisodeRecorder:
    """Write one episode to ``path`` (an .rrd file) through a private Rerun stream.

    Args:
        path: output .rrd file (parent folders are created).
        scene: optional :class:`grare_sim.sim.scene.Scene`; when given the
            static cell is logged at once (see :meth:`log_static`).
        model: MjModel (defaults to ``scene.model``).
        recording_id: Rerun recording id (default: file stem + random suffix,
            so re-recorded files never merge in the viewer).
    """

    def __init__(self, path, scene=None, model=None, *, recording_id: str | None = None):
        import rerun as rr  # lazily: runs without --rerun never load the SDK

        self._rr = rr
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        rid = recording_id or f"{self.path.stem}-{uuid.uuid4().hex[:8]}"
        # Not the global/thread-default stream: independent recorders must not interfere.
        self.stream = rr.RecordingStream(APPLICATION_ID, recording_id=rid)
        self.stream.save(self.path)
        self._closed = False
        self._body_ids: np.ndarray | None = None  # object bodies, from the scene or 'obj<i>' names
        self._robot: tuple | None = None  # (body ids, segment index pairs, tcp site id), built lazily
        self._samples: list = []  # buffered physics samples, see log_physics
        self._cycle: int | None = None  # current cycle, stamped on buffered physics samples
        self._sim_time: float | None = None  # latest physics sample time
        self._executed = 0
        self._successes = 0
        if scene is not None or model is not None:
            self.log_static(scene, model)

    # --- static cell ------------------------------------------------------
    def log_static(self, scene=None, model=None, data=None) -> None:
        """Log the cell boxes and the object meshes once, as static data.

        Object meshes go to ``world/objects/obj<i>`` in their body frame; only
        their Transform3D is logged later (:meth:`log_physics`), so the mesh
        is stored once per file. Transforms are never static here: static
        data would shadow every later pose.

        Args:
            scene: Scene-like object with ``assets`` (``visual_mesh()``) and ``body_ids``.
            model: MjModel (defaults to ``scene.model``).
            data: MjData for the box poses and the initial object poses;
                default a fresh MjData after ``mj_forward`` (boxes only).
        """
        import mujoco

        rr, s = self._rr, self.stream
        model = model if model is not None else getattr(scene, "model", None)
        if model is not None:
            box_data = data
            if box_data is None:
                box_data = mujoco.MjData(model)
                mujoco.mj_forward(model, box_data)
            for name in STATIC_BODIES:
                self._log_body_boxes(model, box_data, name)
        if scene is not None:
            self._body_ids = np.asarray(scene.body_ids, dtype=np.int64)
            for i, asset in enumerate(scene.assets):
                mesh = asset.visual_mesh()
                s.log(f"world/objects/obj{i}", rr.Mesh3D(
                    vertex_positions=np.asarray(mesh.vertices, np.float32),
                    triangle_indices=np.asarray(mesh.faces, np.uint32),
                    vertex_normals=np.asarray(mesh.vertex_normals, np.float32),
                    albedo_factor=object_color(i)), static=True)
            # segmentation class i+1 = object i; 0 = background (ids are shifted by one)
            infos = [rr.AnnotationInfo(id=0, label="background", color=(0, 0, 0))]
            infos += [rr.AnnotationInfo(id=i + 1, label=f"obj{i}", color=tuple(object_color(i)[:3].tolist()))
                      for i in range(len(scene.assets))]
            s.log("camera/segmentation", rr.AnnotationContext(infos), static=True)
        if data is not None and model is not None:
            self.log_physics(data, float(data.time), model=model)

    def _log_body_boxes(self, model, data, body: str) -> None:
        import mujoco

        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
        if b < 0:
            return  # a reduced test cell may lack some bodies
        geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == b
                 and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX and model.geom_contype[g]]
        if not geoms:
            return
        quats = []
        for g in geoms:
            q = np.empty(4)
            mujoco.mju_mat2Quat(q, data.geom_xmat[g])
            quats.append(self._rr.Quaternion(xyzw=[q[1], q[2], q[3], q[0]]))  # MuJoCo is wxyz
        self.stream.log(f"world/cell/{body}", self._rr.Boxes3D(
            half_sizes=model.geom_size[geoms], centers=data.geom_xpos[geoms], quaternions=quats,
            colors=CELL_COLORS.get(body, (150, 150, 150, 255)), fill_mode="solid"), static=True)

    # --- per cycle --------------------------------------------------------
    def log_observation(self, cycle: int, obs, scores_by_order: dict) -> None:
        """Log one observation: images, pinhole, cloud and the top candidates of each order.

        Args:
            cycle: value on the ``cycle`` timeline.
            obs: :class:`grare_sim.episode.Observation`.
            scores_by_order: order name -> (K,) scores over ``obs.candidates``
                (higher = tried first).
        """
        rr, s = self._rr, self.stream
        self._set_cycle(cycle)
        f = obs.frame
        h, w = f.depth.shape
        s.log("camera/rgb", rr.Image(f.rgb))
        s.log("camera/depth", rr.DepthImage(np.asarray(f.depth, np.float32), meter=1.0))
        if f.segmentation is not None:
            s.log("camera/segmentation", rr.SegmentationImage((np.asarray(f.segmentation) + 1).astype(np.uint16)))
        T = np.asarray(f.T_world_cam, np.float64)
        s.log("world/camera", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]),
              rr.Pinhole(image_from_camera=f.intrinsics, resolution=[w, h], image_plane_distance=0.05))
        pts, pix = f.point_cloud(stride=CLOUD_STRIDE)
        s.log("world/cloud", rr.Points3D(pts @ T[:3, :3].T + T[:3, 3], colors=f.rgb[pix[:, 0], pix[:, 1]],
                                          radii=0.0015))
        cands = obs.candidates
        for name, scores in scores_by_order.items():
            scores = np.asarray(scores, np.float64)
            if len(scores) != len(cands):
                raise ValueError(f"order {name!r}: {len(scores)} scores for {len(cands)} candidates")
            top = np.argsort(-scores, kind="stable")[:TOP_K]
            s.log(f"world/candidates/{name}", rr.LineStrips3D(
                gripper_outlines(cands, T, top), colors=score_colors(scores[top]), radii=0.0006))
        s.log("world/selected", rr.Clear(recursive=False))  # last cycle's pick is not in this frame
        s.log("log/observation", rr.TextLog(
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
            s.log("world/selected", rr.Clear(recursive=False))
            return
        s.log("world/selected", rr.LineStrips3D(
            gripper_outlines(obs.candidates, obs.frame.T_world_cam, [slot]), colors=(40, 140, 255, 255),
            radii=0.0025, labels=[f"{order} slot {slot}".strip()], show_labels=True))

    # --- physics ------------------------------------------------------------
    def _robot_index(self, model) -> tuple:
        """(robot body ids, (M, 2) segment endpoints as indices into them, TCP site id or -1)."""
        import mujoco

        ids = [b for b in range(model.nbody) if (model.body(b).name or "").startswith(ROBOT_PREFIX)]
        pos = {b: k for k, b in enumerate(ids)}
        segs = [(pos[int(model.body_parentid[b])], pos[b]) for b in ids if int(model.body_parentid[b]) in pos]
        tcp = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, TCP_SITE)
        return np.array(ids, np.int64), np.array(segs, np.int64).reshape(-1, 2), tcp

    def _init_physics(self, model) -> None:
        import mujoco

        if self._body_ids is None:
            ids = []
            while (b := mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"obj{len(ids)}")) >= 0:
                ids.append(b)  # scene naming: obj0, obj1, ...
            self._body_ids = np.array(ids, np.int64)
        self._robot = self._robot_index(model)
        # Style once as static components; the samples then carry positions only (cheaper, smaller).
        rr, s = self._rr, self.stream
        s.log("world/robot/bodies", rr.Points3D.from_fields(radii=0.004, colors=(200, 200, 200)), static=True)
        s.log("world/robot/links", rr.LineStrips3D.from_fields(radii=0.003, colors=(120, 120, 130)), static=True)
        s.log("world/robot/tcp", rr.Points3D.from_fields(radii=0.006, colors=(255, 60, 200)), static=True)

    def log_physics(self, data, sim_time: float | None = None, model=None) -> None:
        """Sample object poses and the robot's stick figure at ``sim_time`` (default ``data.time``).

        Cheap enough for an Executor ``on_step`` callback (every ~25 physics
        steps): a call only copies a few arrays; samples are sent in columns
        (one ``send_columns`` per entity) every PHYSICS_BATCH samples and
        before any per-cycle logging, which costs ~15 us per sample instead of
        ~0.1 ms per entity and sample with ``log``.
        """
        if self._robot is None:
            self._init_physics(model if model is not None else data.model)
        ids, _, tcp = self._robot
        self._sim_time = float(data.time if sim_time is None else sim_time)
        self._samples.append((self._sim_time,
                              data.xpos[self._body_ids].copy(), data.xmat[self._body_ids].copy(),
                              data.xpos[ids].copy(), data.site_xpos[tcp].copy() if tcp >= 0 else None))
        if len(self._samples) >= PHYSICS_BATCH:
            self._flush_physics()

    def _flush_physics(self) -> None:
        if not self._samples:
            return
        rr, s = self._rr, self.stream
        times, opos, omat, rpos, tcp = zip(*self._samples)
        self._samples = []
        n = len(times)
        index = [rr.TimeColumn("sim_time", duration=np.array(times))]
        if self._cycle is not None:
            index.append(rr.TimeColumn("cycle", sequence=np.full(n, self._cycle)))
        opos, omat = np.stack(opos), np.stack(omat)
        for i in range(len(self._body_ids)):
            s.send_columns(f"world/objects/obj{i}", indexes=index, columns=rr.Transform3D.columns(
                translation=opos[:, i], mat3x3=omat[:, i].reshape(n, 3, 3)))
        ids, segs, tcp_id = self._robot
        if len(ids):
            rpos = np.stack(rpos)
            s.send_columns("world/robot/bodies", indexes=index,
                           columns=rr.Points3D.columns(positions=rpos.reshape(-1, 3)).partition([len(ids)] * n))
            if len(segs):
                s.send_columns("world/robot/links", indexes=index, columns=rr.LineStrips3D.columns(
                    strips=rpos[:, segs].reshape(-1, 2, 3)).partition([len(segs)] * n))
        if tcp_id >= 0:
            s.send_columns("world/robot/tcp", indexes=index, columns=rr.Points3D.columns(positions=np.stack(tcp)))

    # --- outcome ----------------------------------------------------------
    def log_attempt(self, cycle: int, record) -> None:
        """Log an :class:`grare_sim.episode.AttemptRecord` as text and scalars.

        ``metrics/gsr_running`` is the episode's GSR so far in percent over
        executed attempts (as :func:`grare_sim.metrics.summarize`);
        ``metrics/latency`` is the paper's LAT, detect + order seconds.
        """
        rr, s = self._rr, self.stream
        self._set_cycle(cycle)
        ok = record.outcome == "success"
        if record.executed_slot >= 0:
            self._executed += 1
            self._successes += int(ok)
        t = record.timings
        times = ", ".join(f"{k} {v:.3f}s" for k, v in t.items())
        s.log("log/attempt", rr.TextLog(
            f"cycle {record.cycle}: {record.outcome} | slot {record.executed_slot} rank detector "
            f"{record.rank_detector} order {record.rank_order} | object {record.object} | "
            f"{record.num_candidates} candidates, {record.num_filtered} filtered, {len(record.skipped)} skipped, "
            f"{record.plans} plans ({record.failed_plans} failed) | {times}", level="INFO" if ok else "WARN"))
        s.log("metrics/success", rr.Scalars(float(ok)))
        if self._executed:
            s.log("metrics/gsr_running", rr.Scalars(100.0 * self._successes / self._executed))
        s.log("metrics/latency", rr.Scalars(float(t.get("detect", 0.0) + t.get("order", 0.0))))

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


def view(path, *, block: bool = False) -> None:
    """Open an .rrd file in the Rerun viewer, or say how to when there is no display.

    Args:
        path: the .rrd file.
        block: wait for the viewer to exit.
    """
    path = Path(path)
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        print(f"no display: copy {path} to a machine with one and run `rerun {path.name}`, "
              f"or run `rerun --serve-web {path}` here and open the printed URL in a browser")
        return
    exe = shutil.which("rerun")
    cmd = [exe, str(path)] if exe else [sys.executable, "-m", "rerun", str(path)]
    proc = subprocess.Popen(cmd)
    if block:
        proc.wait()
