"""A bench run directory: its config, an exclusive lock, and records that are checked on read.

``config.json`` is the snapshot a resumed run must match; every record in
``attempts.jsonl`` and ``episodes.jsonl`` carries the config's hash (``run``).
Reading never drops a line silently: each damaged, foreign, duplicate or
incomplete record is a :class:`Problem` naming its file and line, and
:meth:`RunDir.repair` rewrites both files atomically with only whole, unique,
matching records, moving the rest to ``rejected.jsonl`` so nothing is lost.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import math
import os
from dataclasses import dataclass, field
from collections.abc import Callable
from pathlib import Path
from typing import TextIO

from grare_sim.errors import ConfigError, GrareSimError, StorageError
from grare_sim.record_fields import attempt_problem, bad_config, episode_problem

CONFIG_FILE, ATTEMPTS_FILE, EPISODES_FILE, SUMMARY_FILE = "config.json", "attempts.jsonl", "episodes.jsonl", \
    "summary.json"
REJECTED_FILE, LOCK_FILE = "rejected.jsonl", ".lock"


def config_hash(cfg: dict) -> str:
    return hashlib.sha1(json.dumps(cfg, sort_keys=True).encode()).hexdigest()[:12]


def strict(obj):
    """``obj`` with every non-finite float as None: strict JSON readers reject NaN and Infinity."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict(v) for v in obj]
    if hasattr(obj, "item") and getattr(obj, "ndim", None) == 0:  # numpy scalars
        return strict(obj.item())
    if hasattr(obj, "tolist"):
        return strict(obj.tolist())
    return obj


def dumps(obj, **kw) -> str:
    return json.dumps(strict(obj), allow_nan=False, **kw)


def write_atomic(path: Path, text: str) -> None:
    """Write through a temporary file and a rename: a reader sees the old file or the new, whole one.
    A failed write (no space left, say) leaves the old file and no temporary; one StorageError line."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        tmp.replace(path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise StorageError(f"cannot write {path}: {_why(exc)}") from None


def _why(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


@dataclass(frozen=True)
class Problem:
    file: str
    line: int
    reason: str
    text: str = ""

    def __str__(self) -> str:
        return f"{self.file}:{self.line}: {self.reason}"


@dataclass
class Records:
    """What a run directory holds, checked."""

    config: dict
    episodes: list  # finished episodes (attempts attached), file order
    errors: list  # episodes that raised: recorded outcomes, counted in every table
    problems: list = field(default_factory=list)  # damaged, foreign, duplicate, incomplete records
    in_flight: list = field(default_factory=list)  # attempt lines of episodes a stopped run had not finished
    keep: dict = field(default_factory=dict)  # file name -> the raw lines a repair keeps

    @property
    def keys(self) -> set:
        return {e["key"] for e in self.episodes} | {e["key"] for e in self.errors}

    def skipped(self) -> dict:
        """Counts of records left out, by reason (summaries print them)."""
        out: dict = {}
        for p in self.problems:
            kind = p.reason.split(":")[0]
            out[kind] = out.get(kind, 0) + 1
        if self.in_flight:
            out["attempt of an unfinished episode"] = len(self.in_flight)
        return out


def _parse_lines(path: Path, cfg_hash: str, required: tuple,
                 check: Callable[[dict], str | None] | None = None) -> tuple[list, list]:
    """(kept (line number, raw, record), problems) of one JSON-lines file; ``check(rec)`` says why a
    record's fields cannot be read (see :mod:`grare_sim.record_fields`), or None."""
    rows: list[tuple[int, str, dict]]
    problems: list[Problem]
    why: str | None
    rows, problems = [], []
    if not path.is_file():
        return rows, problems
    data = path.read_bytes()
    lines = data.split(b"\n")
    torn_last = bool(lines) and lines[-1] != b""
    if not torn_last:
        lines = lines[:-1]
    for i, raw in enumerate(lines, start=1):
        text = raw.decode("utf-8", errors="replace")
        if not text.strip():
            continue
        try:
            rec = json.loads(text)
        except (json.JSONDecodeError, RecursionError):
            why = "torn last line (a write cut short)" if torn_last and i == len(lines) else "damaged: not valid JSON"
            problems.append(Problem(path.name, i, why, text))
            continue
        if not isinstance(rec, dict) or any(k not in rec for k in required):
            problems.append(Problem(path.name, i, f"damaged: not a record (needs {', '.join(required)})", text))
            continue
        if "run" not in rec:  # every line bench writes carries the hash: this one came from elsewhere
            problems.append(Problem(path.name, i, f"foreign: no run hash (this run {cfg_hash}): not written by "
                                                  f"this run", text))
            continue
        if rec["run"] != cfg_hash:
            problems.append(Problem(path.name, i, f"foreign: written under another configuration "
                                                  f"(hash {_shown(rec['run'])}, this run {cfg_hash})", text))
            continue
        why = check(rec) if check else None
        if why:
            problems.append(Problem(path.name, i, f"damaged: {why}", text))
            continue
        rows.append((i, text, rec))
    return rows, problems


def _shown(v) -> str:
    text = repr(v) if not isinstance(v, str) else v
    return text if len(text) <= 40 else text[:37] + "..."


def _outside(cfg: dict, rec: dict) -> str | None:
    """Why an episode record is not one of the run's episodes (order, scene, episode), or None."""
    if rec["order"] not in cfg["orders"]:
        return f"order {rec['order']!r} is not one of the run's ({', '.join(cfg['orders'])})"
    per_scene = cfg.get("episodes_per_scene")
    if isinstance(per_scene, int) and rec["episode"] >= per_scene:
        return f"episode {rec['episode']} beyond the run's {per_scene} per scene"
    scenes = cfg.get("scenes") or ()
    if scenes and rec["scene"] not in scenes:
        return f"scene {rec['scene']} is not one of the run's ({', '.join(map(str, scenes))})"
    if not scenes:
        try:
            from grare_sim.sim.suites import load_suite

            last = load_suite(cfg["suite"]).num_scenes
        except GrareSimError:  # the suite file is gone: the range cannot be told
            return None
        if rec["scene"] > last:
            return f"scene {rec['scene']} beyond suite {cfg['suite']!r}'s {last}"
    return None


class RunDir:
    """One run directory. ``lock()`` before writing; reading needs no lock."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self._lock_fh: TextIO | None = None

    # --- config --------------------------------------------------------------
    def read_config(self) -> dict:
        p = self.path / CONFIG_FILE
        if not p.is_file():
            if self.has_records():
                raise ConfigError(f"{self.path} holds records but no {CONFIG_FILE}: refusing to adopt them "
                                  f"under a new configuration; restore {CONFIG_FILE} or use a new --out")
            raise ConfigError(f"{self.path} is not a bench run directory (no {CONFIG_FILE}); "
                              f"run `grare-sim bench --out {self.path}`")
        try:
            cfg = json.loads(p.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{p} is damaged ({exc.__class__.__name__}: not valid JSON); "
                              f"restore it or use a new --out") from None
        if not isinstance(cfg, dict) or not {"detector", "suite", "orders", "seed"} <= set(cfg):
            raise ConfigError(f"{p} is not a bench configuration (an object with detector, suite, orders, seed); "
                              f"restore it or use a new --out")
        why = bad_config(cfg)
        if why:
            raise ConfigError(f"{p} is damaged ({why}); restore it or use a new --out")
        return cfg

    def has_records(self) -> bool:
        return any((self.path / f).is_file() and (self.path / f).stat().st_size
                   for f in (ATTEMPTS_FILE, EPISODES_FILE))

    def check_or_write_config(self, new: dict) -> None:
        """A new directory gets ``new``; an existing run must have been made with the same options."""
        if (self.path / CONFIG_FILE).is_file() or self.has_records():
            old = self.read_config()
            diff = [k for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]
            if diff:
                k = diff[0]
                if k == "environment":
                    from grare_sim.environment import differences

                    raise ConfigError(f"{self.path} holds a run made in another environment "
                                      f"({', '.join(differences(old.get(k), new.get(k))[:6])}; there / now); "
                                      f"use a new --out, or the environment it was made in")
                if k == "suite_sha":
                    raise ConfigError(f"{self.path} holds a run of another version of suite "
                                      f"{new.get('suite')!r} (its file changed since); use a new --out")
                raise ConfigError(f"{self.path} holds a run with another configuration ({k}: {old.get(k)!r} there, "
                                  f"{new.get(k)!r} now); use a new --out or the same options")
            return
        self.path.mkdir(parents=True, exist_ok=True)
        write_atomic(self.path / CONFIG_FILE, json.dumps(new, indent=2))

    # --- lock ------------------------------------------------------------------
    def lock(self) -> None:
        """Hold the directory exclusively until :meth:`unlock` or process exit (kill -9 included)."""
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            fh = open(self.path / LOCK_FILE, "a+")
        except OSError as exc:
            raise StorageError(f"cannot write the run directory {self.path}: {_why(exc)}; use another --out") from None
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read().strip() or "unknown"
            fh.close()
            raise ConfigError(f"{self.path} is in use by another grare-sim process (PID {holder}); wait for it "
                              f"to finish or use another --out") from None
        try:
            fh.seek(0)
            fh.truncate()
            fh.write(str(os.getpid()))
            fh.flush()
        except OSError as exc:  # the PID only names the holder; the flock is the lock
            fh.close()
            raise StorageError(f"cannot write {self.path / LOCK_FILE}: {_why(exc)}; free space and rerun "
                               f"the same command (nothing was run yet)") from None
        self._lock_fh = fh

    def unlock(self) -> None:
        if self._lock_fh is not None:
            self._lock_fh.close()  # closing releases the flock
            self._lock_fh = None

    # --- records -----------------------------------------------------------------
    def read(self) -> Records:
        cfg = self.read_config()
        h = config_hash(cfg)
        ep_rows, problems = _parse_lines(self.path / EPISODES_FILE, h, ("key", "order", "scene", "episode"),
                                         episode_problem)
        at_rows, at_problems = _parse_lines(self.path / ATTEMPTS_FILE, h, ("episode_key", "cycle"), attempt_problem)
        problems += at_problems
        first_ep: dict = {}
        for i, text, rec in ep_rows:
            outside = _outside(cfg, rec)
            if outside:
                problems.append(Problem(EPISODES_FILE, i, f"foreign: episode {rec['key']} is not in this run's "
                                                          f"configuration ({outside})", text))
            elif rec["key"] in first_ep:
                problems.append(Problem(EPISODES_FILE, i, f"duplicate: episode {rec['key']} already on line "
                                                          f"{first_ep[rec['key']][0]}", text))
            else:
                first_ep[rec["key"]] = (i, text, rec)
        by_key: dict = {}
        for i, text, rec in at_rows:
            cycles = by_key.setdefault(rec["episode_key"], {})
            if rec["cycle"] in cycles:
                problems.append(Problem(ATTEMPTS_FILE, i, f"duplicate: cycle {rec['cycle']} of {rec['episode_key']} "
                                                          f"already on line {cycles[rec['cycle']][0]}", text))
            else:
                cycles[rec["cycle"]] = (i, text, rec)
        episodes, errors, keep_ep, keep_at = [], [], [], []
        for key, (i, text, rec) in first_ep.items():
            cycles = by_key.pop(key, {})
            if "error" in rec:
                errors.append(rec)
                keep_ep.append((i, text))
                problems += [Problem(ATTEMPTS_FILE, j, f"incomplete: attempt of errored episode {key}", t)
                             for j, t, _ in cycles.values()]
                continue
            want = rec.get("cycles", len(cycles))
            if len(cycles) != want or sorted(cycles) != list(range(1, want + 1)):
                problems.append(Problem(EPISODES_FILE, i, f"incomplete: episode {key} has {len(cycles)} of its "
                                                          f"{want} attempt lines; it runs again", text))
                problems += [Problem(ATTEMPTS_FILE, j, f"incomplete: attempt of episode {key} (line {i})", t)
                             for j, t, _ in cycles.values()]
                continue
            rec = dict(rec, attempts=[cycles[c][2] for c in sorted(cycles)])
            episodes.append(rec)
            keep_ep.append((i, text))
            keep_at += [(cycles[c][0], cycles[c][1]) for c in sorted(cycles)]
        in_flight = [Problem(ATTEMPTS_FILE, i, f"in flight: attempt of unfinished episode {key}", t)
                     for key, cycles in by_key.items() for i, t, _ in cycles.values()]
        keep = {EPISODES_FILE: [t for _, t in sorted(keep_ep)], ATTEMPTS_FILE: [t for _, t in sorted(keep_at)]}
        problems.sort(key=lambda p: (p.file, p.line))
        return Records(cfg, episodes, errors, problems, in_flight, keep)

    def needs_repair(self, recs: Records) -> bool:
        return bool(recs.problems or recs.in_flight)

    def repair(self, recs: Records) -> int:
        """Rewrite both record files with the kept lines; dropped lines go to rejected.jsonl. Needs the lock."""
        dropped = recs.problems + recs.in_flight
        if not dropped:
            return 0
        try:
            with open(self.path / REJECTED_FILE, "a") as fh:
                for p in dropped:
                    fh.write(json.dumps({"file": p.file, "line": p.line, "reason": p.reason, "text": p.text}) + "\n")
                fh.flush()
                os.fsync(fh.fileno())
        except OSError as exc:  # the record files are not rewritten until their dropped lines are kept here
            raise StorageError(f"cannot write {self.path / REJECTED_FILE}: {_why(exc)}; the records are untouched: "
                               f"free space and rerun the same command") from None
        for name, lines in recs.keep.items():
            if (self.path / name).is_file() or lines:
                write_atomic(self.path / name, "".join(line + "\n" for line in lines))
        return len(dropped)

    def append(self, name: str, rows: list, cfg_hash: str) -> None:
        """Append whole records (one fsync'd write); a torn last line is first closed off."""
        path = self.path / name
        text = "".join(dumps(dict(r, run=cfg_hash)) + "\n" for r in rows)
        try:
            if path.is_file() and path.stat().st_size:
                with open(path, "rb") as fh:
                    fh.seek(-1, os.SEEK_END)
                    text = ("\n" if fh.read(1) != b"\n" else "") + text
            with open(path, "a") as fh:
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
        except OSError as exc:
            # a part-written line reads as torn and is set aside on resume; its episode runs again
            raise StorageError(f"cannot write {path}: {_why(exc)}; nothing recorded before is lost: free space "
                               f"and rerun the same command to resume (episodes not yet recorded run again)") from None


def load_records(out: Path):
    """The checked records of a run directory (:class:`Records`); never writes."""
    return RunDir(out).read()


def load_run(out: Path) -> tuple[dict, list]:
    """(config dict, finished episodes with their attempts) of a run directory."""
    recs = load_records(out)
    return recs.config, recs.episodes
