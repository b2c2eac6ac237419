"""What each field of a run directory's records must hold, checked before a record is adopted.

Reports, plots and resumes read these fields without further checks, so a
record whose field has another type (a hand edit, another program, a damaged
disk) is reported as damaged with the field named, never adopted.
"""

from __future__ import annotations

import math


def _int(v, lo=None) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and (lo is None or v >= lo)


def _num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


INT = ("an integer", _int)
COUNT = ("an integer of at least 0", lambda v: _int(v, 0))
POSITIVE = ("an integer of at least 1", lambda v: _int(v, 1))
NUM_OR_NULL = ("a number or null", lambda v: v is None or _num(v))
STR = ("a string", lambda v: isinstance(v, str))
STR_OR_NULL = ("a string or null", lambda v: v is None or isinstance(v, str))
LIST = ("a list", lambda v: isinstance(v, list))
STR_LIST = ("a list of strings", lambda v: isinstance(v, list) and all(isinstance(x, str) for x in v))
DICT = ("an object", lambda v: isinstance(v, dict))
TIMINGS = ("an object of numbers (seconds)", lambda v: isinstance(v, dict) and all(_num(x) for x in v.values()))
SCORES = ("an object with 'quantiles' (none or 7 finite numbers) and 'executed' (a number or null)",
          lambda v: isinstance(v, dict) and _quantiles(v.get("quantiles", [])) and NUM_OR_NULL[1](v.get("executed")))


def _quantiles(q) -> bool:
    return q is None or (isinstance(q, list) and (len(q) in (0, 7))
                         and all(_num(x) and math.isfinite(x) for x in q))


# field -> (kind, required); kinds are (description, test)
EPISODE = {"key": (STR, True), "order": (STR, True), "scene": (POSITIVE, True), "episode": (COUNT, True),
           "objects_total": (COUNT, True), "objects_placed": (COUNT, True), "objects_left": (COUNT, True),
           "pushed_out": (LIST, True), "difficulty": (STR, True), "cycles": (COUNT, False),
           "scene_seed": (INT, False), "detector": (STR, False), "objects": (STR_LIST, False),
           "end_reason": (STR, False), "wall_seconds": (NUM_OR_NULL, False), "sim_seconds": (NUM_OR_NULL, False),
           "rerun": (STR_OR_NULL, False), "run": (STR, False)}
ERRORED = {"key": (STR, True), "order": (STR, True), "scene": (POSITIVE, True), "episode": (COUNT, True),
           "error": (STR, True), "scene_seed": (INT, False), "run": (STR, False)}
ATTEMPT = {"episode_key": (STR, True), "cycle": (POSITIVE, True), "outcome": (STR, True),
           "executed_slot": (INT, False), "rank_detector": (INT, False), "rank_order": (INT, False),
           "object": (INT, False), "num_candidates": (COUNT, False), "num_filtered": (COUNT, False),
           "rejected": (DICT, False), "skipped": (LIST, False), "plans": (COUNT, False),
           "failed_plans": (COUNT, False), "retries": (COUNT, False), "gap": (NUM_OR_NULL, False),
           "pushed_out": (LIST, False), "timings": (TIMINGS, False), "label": (DICT, False),
           "lost_at": (STR_OR_NULL, False), "scores": (SCORES, False), "run": (STR, False)}
EXECUTED = ("rank_detector", "rank_order", "timings")  # what the tables read of an executed attempt


def bad_field(rec: dict, fields: dict) -> str | None:
    """Why ``rec`` cannot be adopted (a field missing or of the wrong kind), or None."""
    for name, ((what, test), required) in fields.items():
        if name not in rec:
            if required:
                return f"field {name!r} is missing"
            continue
        if not test(rec[name]):
            return f"field {name!r} must be {what}, got {_shown(rec[name])}"
    return None


def episode_problem(rec: dict) -> str | None:
    why = bad_field(rec, ERRORED if "error" in rec else EPISODE)
    if why is None and rec["key"] != f"{rec['order']}/s{rec['scene']}/e{rec['episode']}":
        why = f"key {rec['key']!r} does not match its order, scene and episode"
    return why


def attempt_problem(rec: dict) -> str | None:
    why = bad_field(rec, ATTEMPT)
    if why is None and rec.get("executed_slot", -1) >= 0:
        missing = [k for k in EXECUTED if k not in rec]
        if missing:
            why = f"field {missing[0]!r} is missing (the attempt executed a grasp)"
    return why


def _shown(v) -> str:
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + "..."


CONFIG = {"detector": (STR, True), "suite": (STR, True), "orders": (STR_LIST, True), "seed": (INT, True),
          "episodes_per_scene": (POSITIVE, False), "scenes": (("a list of integers", lambda v: isinstance(v, list)
                                                              and all(_int(x) for x in v)), False),
          "planner": (STR, False), "masks": (STR, False), "max_cycles": (POSITIVE, False)}


def bad_config(cfg: dict) -> str | None:
    """Why a run's config.json cannot be read as one (a field of the wrong kind), or None."""
    why = bad_field(cfg, CONFIG)
    if why is None and not cfg["orders"]:
        why = "field 'orders' is empty"
    return why
