"""Open recordings: one episode's .rrd, or every order's episode of one scene side by side."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from grare_sim.errors import ConfigError
from grare_sim.viz.recorder import APPLICATION_ID


def scene_recordings(run_dir, scene: int, episode: int = 0) -> dict:
    """order -> .rrd path of scene ``scene``, episode ``episode`` of a bench run, in the run's order.

    Raises:
        ConfigError: the run has no finished episode of that scene, or it was
            run without ``--rerun``; the message lists the scenes it has.
    """
    from grare_sim.rundir import load_run

    run_dir = Path(run_dir)
    cfg, episodes = load_run(run_dir)
    have = sorted({(e["scene"], e["episode"]) for e in episodes})
    mine = {e["order"]: e for e in episodes if e["scene"] == scene and e["episode"] == episode}
    if not mine:
        shown = ", ".join(f"{s}" + (f" (episode {k})" if k else "") for s, k in have) or "none"
        raise ConfigError(f"{run_dir} has no finished episode {episode} of scene {scene}; "
                          f"finished scenes: {shown}")
    out = {}
    for order in cfg["orders"]:
        e = mine.get(order)
        if e is None:
            continue
        # the stored path is relative to where bench ran: look for the file in this run's rerun/ folder
        path = run_dir / "rerun" / Path(e.get("rerun") or f"{cfg['detector']}-{order}-s{scene}-e{episode}.rrd").name
        if not path.is_file():
            raise ConfigError(f"{run_dir} has no recording of {order} in scene {scene} ({path.name} missing); "
                              f"record one with `grare-sim bench --rerun --scenes {scene} --out NEW_DIR`")
        out[order] = path
    return out


def combine_scene(run_dir, scene: int, episode: int = 0, out=None) -> Path:
    """Write one recording holding every order's episode of a scene, each under ``/<order>/``.

    The episodes' chunks are copied as recorded (same timelines, same
    values), re-rooted so the orders sit side by side; the layout is
    :func:`grare_sim.viz.blueprint.episode_blueprint` over the orders.

    Args:
        run_dir: a bench run directory recorded with ``--rerun``.
        scene, episode: which scene-episode.
        out: output file (default ``RUN_DIR/rerun/<detector>-s<scene>-e<episode>-orders.rrd``).

    Returns:
        The written path.
    """
    import rerun as rr
    from rerun.chunk import RrdReader

    from grare_sim.viz.blueprint import episode_blueprint

    paths = scene_recordings(run_dir, scene, episode)
    run_dir = Path(run_dir)
    det = next(iter(paths.values())).name.split("-")[0]
    out = Path(out) if out else run_dir / "rerun" / f"{det}-s{scene}-e{episode}-orders.rrd"
    out.parent.mkdir(parents=True, exist_ok=True)
    stream = rr.RecordingStream(APPLICATION_ID, recording_id=f"{run_dir.name}-s{scene}-e{episode}-orders")
    stream.save(out, default_blueprint=episode_blueprint(list(paths), [f"{o} order" for o in paths]))
    for order, path in paths.items():
        reader = RrdReader(path)
        for chunk in reader.stream(store=reader.recordings()[0]).to_chunks():
            if chunk.entity_path.startswith("/__"):
                continue  # the episode's own recording properties
            stream.send_chunks(chunk.with_entity_path(f"/{order}{chunk.entity_path}"))
    stream.flush()
    stream.disconnect()
    return out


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
