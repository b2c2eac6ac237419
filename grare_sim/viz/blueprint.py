"""The default Rerun layout sent with every recording: one column of panels per order.

A single episode's file has its entities at the root (``/world/...``); a
scene's combined file (:func:`grare_sim.viz.viewer.combine_scene`) has one
root per order (``/detector/world/...``, ``/grare/world/...``) and the same
panels side by side, so the orders can be compared cycle by cycle.
"""

from __future__ import annotations


def _p(root: str, sub: str) -> str:
    return f"/{root}/{sub}" if root else f"/{sub}"


def order_panels(root: str, label: str):
    """The panels of one order: 3-D scene, wrist camera, candidates; log and metrics."""
    import rerun.blueprint as rrb

    world = _p(root, "world")
    tag = f" ({label})" if label else ""
    scene = rrb.Spatial3DView(
        origin=world, name=f"3-D scene{tag}",
        # the candidate layers have their own panel; the depth image's own 3-D points double the cloud
        contents=["+ $origin/**", "- $origin/candidates/**", "- $origin/camera/depth",
                  "- $origin/camera/segmentation"],
        eye_controls=rrb.EyeControls3D(position=(0.95, -0.75, 0.75), look_target=(0.2, 0.05, 0.05),
                                       eye_up=(0, 0, 1)))
    camera = rrb.Spatial2DView(
        origin=_p(root, "world/camera"), name=f"wrist camera{tag}",
        contents=["+ $origin/rgb", "+ $origin/segmentation", _p(root, "world/selected"),
                  _p(root, "world/candidates/**")])
    cands = rrb.Spatial3DView(
        origin=world, name=f"top-50 candidates by score{tag}",
        contents=["+ $origin/cloud", "+ $origin/candidates/**", "+ $origin/selected", "+ $origin/cell/grasp_bin"],
        eye_controls=rrb.EyeControls3D(position=(0.45, -0.25, 0.45), look_target=(0.27, 0.0, 0.03),
                                       eye_up=(0, 0, 1)))
    return scene, camera, cands


def episode_blueprint(roots=("",), labels=None):
    """Blueprint for the orders under ``roots`` ('' = the root of a single-episode file).

    Layout: one column per order (3-D scene over wrist camera over candidate
    panel), then a column with the attempt log and the metrics of every order.
    The time panel opens on the ``cycle`` timeline.
    """
    import rerun.blueprint as rrb

    roots = list(roots)
    labels = list(labels) if labels is not None else [r for r in roots]
    columns = []
    for root, label in zip(roots, labels):
        scene, camera, cands = order_panels(root, label)
        columns.append(rrb.Vertical(scene, rrb.Horizontal(camera, cands), row_shares=[3, 2], name=label or "episode"))
    side = rrb.Vertical(
        rrb.TimeSeriesView(origin="/", name="running GSR (%)",
                           contents=[_p(r, "metrics/gsr_running") for r in roots]),
        rrb.TimeSeriesView(origin="/", name="latency: detect + order (s)",
                           contents=[_p(r, "metrics/latency") for r in roots]),
        rrb.TextLogView(origin="/", name="attempt log", contents=[_p(r, "log/**") for r in roots]),
        row_shares=[1, 1, 2], name="log and metrics")
    return rrb.Blueprint(
        rrb.Horizontal(*columns, side, column_shares=[3] * len(columns) + [2]),
        rrb.TimePanel(timeline="cycle", state="expanded"),
        rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
        collapse_panels=False)
