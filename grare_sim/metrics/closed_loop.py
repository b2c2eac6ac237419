"""Closed-loop metrics over episode records (pure functions; the paper's Table real_robot).

An episode record is a dict with at least ``attempts`` (list of AttemptRecord
dicts), ``objects_total``, ``objects_placed``, ``objects_left``,
``pushed_out`` and ``difficulty``. An *attempt* in GSR/MCF is an executed
grasp; cycles in which no candidate could be executed are not attempts.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

LATENCY_PARTS = ("detect", "order", "ik", "plan", "execute_wall")


def executed(attempts: list) -> list:
    return [a for a in attempts if a.get("executed_slot", -1) >= 0]


def successes(attempts: list) -> int:
    return sum(a["outcome"] == "success" for a in executed(attempts))


def max_consecutive_failures(attempts: list) -> int:
    """Longest run of failed executed attempts (paper's MCF, per scene)."""
    best = run = 0
    for a in executed(attempts):
        run = 0 if a["outcome"] == "success" else run + 1
        best = max(best, run)
    return best


def cleared(episode: dict) -> bool:
    """Completion: every object of the scene ended in the placement bin."""
    return episode["objects_placed"] == episode["objects_total"]


def empty_bin_views(episode: dict) -> list:
    """The episode's closing views of an empty grasping bin: its trailing cycles that executed nothing,
    when no object is left in the bin. The stopping rule ends every such episode with them; they are
    not failures (a view of a bin that still holds objects and yields no candidate is)."""
    if episode.get("objects_left", 1) != 0:
        return []
    tail = []
    for a in reversed(episode["attempts"]):
        if a.get("executed_slot", -1) >= 0 or a["outcome"] not in ("no_candidate", "bin_empty"):
            break
        tail.append(a)
    return tail


def _stats(values) -> dict:
    v = np.asarray(list(values), dtype=np.float64)
    if len(v) == 0:
        return {"mean": float("nan"), "min": float("nan"), "max": float("nan"), "n": 0}
    return {"mean": float(v.mean()), "min": float(v.min()), "max": float(v.max()), "n": int(len(v))}


def summarize(episodes: list) -> dict:
    """All figures for one (detector, order) over its episodes."""
    attempts = [a for e in episodes for a in e["attempts"]]
    exe = executed(attempts)
    n_succ = successes(attempts)
    by_diff: dict = {}
    for e in episodes:
        d = by_diff.setdefault(e["difficulty"], {"episodes": 0, "cleared": 0, "attempts": 0, "successes": 0})
        d["episodes"] += 1
        d["cleared"] += int(cleared(e))
        d["attempts"] += len(executed(e["attempts"]))
        d["successes"] += successes(e["attempts"])
    for d in by_diff.values():
        d["CR"] = 100.0 * d["cleared"] / d["episodes"]
        d["GSR"] = 100.0 * d["successes"] / d["attempts"] if d["attempts"] else float("nan")
    lat = [a["timings"].get("detect", 0.0) + a["timings"].get("order", 0.0) for a in exe]
    ranks_d = [a["rank_detector"] for a in exe]
    ranks_r = [a["rank_order"] for a in exe]
    shifts = Counter("promoted" if r < d else "demoted" if r > d else "same" for d, r in zip(ranks_d, ranks_r))
    mcf = [max_consecutive_failures(e["attempts"]) for e in episodes]
    closing = {id(a) for e in episodes for a in empty_bin_views(e)}
    return {
        "episodes": len(episodes),
        "attempts": len(exe),
        "successes": n_succ,
        "GSR": 100.0 * n_succ / len(exe) if exe else float("nan"),
        "cleared": sum(cleared(e) for e in episodes),
        "CR": 100.0 * sum(cleared(e) for e in episodes) / len(episodes) if episodes else float("nan"),
        "MCF": max(mcf, default=0),
        "MCF_mean": float(np.mean(mcf)) if mcf else float("nan"),
        "LAT": float(np.mean(lat)) if lat else float("nan"),
        "per_difficulty": by_diff,
        "rank_shift": {"promoted": shifts["promoted"], "same": shifts["same"], "demoted": shifts["demoted"],
                       "mean_rank_detector": float(np.mean(ranks_d)) if exe else float("nan"),
                       "mean_rank_order": float(np.mean(ranks_r)) if exe else float("nan")},
        "planning": {"plans": sum(a.get("plans", 0) for a in attempts),
                     "failed_plans": sum(a.get("failed_plans", 0) for a in attempts),
                     "retries": sum(a.get("retries", 0) for a in attempts)},
        "latency": {p: _stats(a["timings"].get(p, 0.0) for a in exe) for p in LATENCY_PARTS},
        "failures": dict(Counter(a["outcome"] for a in attempts
                                 if a["outcome"] not in ("success", "bin_empty") and id(a) not in closing)),
        "empty_bin_views": len(closing),
        "slips_lost_at": dict(Counter(a.get("lost_at") or "unknown" for a in attempts if a["outcome"] == "slip")),
        "objects_left": sum(e["objects_left"] for e in episodes),
        "objects_placed": sum(e["objects_placed"] for e in episodes),
        "pushed_out": sum(len(e["pushed_out"]) for e in episodes),
        "objects_total": sum(e["objects_total"] for e in episodes),
    }
