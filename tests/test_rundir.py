"""Run directories: lock, config hash, damaged lines reported with file and line, repair keeps only
whole, unique, matching records (hand-made records, no physics)."""

import json
import subprocess
import sys
import textwrap

import pytest

from grare_sim.errors import ConfigError
from grare_sim.rundir import ATTEMPTS_FILE, CONFIG_FILE, EPISODES_FILE, REJECTED_FILE, RunDir, config_hash, dumps

CFG = {"detector": "antipodal", "suite": "smoke", "orders": ["detector", "random"], "seed": 0}


def _episode(key: str, cycles: int) -> dict:
    order, scene, ep = key.split("/")
    return {"key": key, "order": order, "scene": int(scene[1:]), "episode": int(ep[1:]), "cycles": cycles,
            "objects_total": 3, "objects_placed": 3, "objects_left": 0, "pushed_out": [], "difficulty": "easy"}


def _attempts(key: str, cycles: int) -> list:
    return [{"episode_key": key, "cycle": c, "outcome": "success", "executed_slot": 0, "rank_detector": 0,
             "rank_order": 0, "timings": {"detect": 0.5, "order": 0.01}, "gap": float("nan")}
            for c in range(1, cycles + 1)]


def _make(tmp_path, keys=("detector/s1/e0", "random/s1/e0", "detector/s2/e0")):
    rd = RunDir(tmp_path)
    rd.check_or_write_config(CFG)
    h = config_hash(CFG)
    for i, k in enumerate(keys):
        rd.append(ATTEMPTS_FILE, _attempts(k, i + 1), h)
        rd.append(EPISODES_FILE, [_episode(k, i + 1)], h)
    return rd


def _keys(recs):
    return sorted(e["key"] for e in recs.episodes)


def test_clean_directory_reads_whole(tmp_path):
    recs = _make(tmp_path).read()
    assert _keys(recs) == ["detector/s1/e0", "detector/s2/e0", "random/s1/e0"]
    assert not recs.problems and not recs.in_flight and recs.skipped() == {}
    assert [len(e["attempts"]) for e in recs.episodes] == [1, 2, 3]


def test_records_are_strict_json(tmp_path):
    _make(tmp_path)
    text = (tmp_path / ATTEMPTS_FILE).read_text()
    assert "NaN" not in text and "Infinity" not in text
    for line in text.splitlines():
        json.loads(line, parse_constant=lambda c: pytest.fail(f"non-strict constant {c}"))
    assert json.loads(dumps({"a": float("inf"), "b": [float("nan"), 1.5]})) == {"a": None, "b": [None, 1.5]}


def test_damaged_middle_line_is_reported_with_file_and_line_and_its_episode_reruns(tmp_path):
    rd = _make(tmp_path)
    lines = (tmp_path / ATTEMPTS_FILE).read_text().splitlines()
    lines[2] = lines[2][:10] + "#garbage"  # the 2nd attempt of random/s1/e0
    (tmp_path / ATTEMPTS_FILE).write_text("\n".join(lines) + "\n")
    recs = rd.read()
    assert _keys(recs) == ["detector/s1/e0", "detector/s2/e0"]
    where = {(p.file, p.line) for p in recs.problems}
    assert (ATTEMPTS_FILE, 3) in where  # the damaged line itself
    assert (EPISODES_FILE, 2) in where  # its episode, now incomplete
    assert any(str(p).startswith(f"{ATTEMPTS_FILE}:3: damaged") for p in recs.problems)
    rd.lock()
    dropped = rd.repair(recs)
    rd.unlock()
    again = rd.read()
    assert not again.problems and not again.in_flight and _keys(again) == _keys(recs)
    rejected = [json.loads(x) for x in (tmp_path / REJECTED_FILE).read_text().splitlines()]
    assert len(rejected) == dropped and any("#garbage" in r["text"] for r in rejected)


def test_torn_last_line_and_in_flight_attempts_are_dropped_by_repair(tmp_path):
    rd = _make(tmp_path)
    h = config_hash(CFG)
    rd.append(ATTEMPTS_FILE, _attempts("random/s2/e0", 2), h)  # in flight when killed
    with open(tmp_path / EPISODES_FILE, "a") as fh:
        fh.write('{"key": "random/s2/e0", "ord')  # torn
    recs = rd.read()
    assert [p.reason for p in recs.problems] == ["torn last line (a write cut short)"]
    assert len(recs.in_flight) == 2 and recs.skipped()["attempt of an unfinished episode"] == 2
    rd.lock()
    rd.repair(recs)
    rd.unlock()
    assert (tmp_path / EPISODES_FILE).read_text().endswith("}\n")
    again = rd.read()
    assert not again.problems and not again.in_flight and len(again.episodes) == 3


def test_duplicates_from_two_writers_keep_the_first(tmp_path):
    rd = _make(tmp_path)
    h = config_hash(CFG)
    rd.append(ATTEMPTS_FILE, _attempts("detector/s1/e0", 1), h)
    rd.append(EPISODES_FILE, [_episode("detector/s1/e0", 1)], h)
    recs = rd.read()
    assert len(recs.episodes) == 3
    assert sorted(p.reason.split(":")[0] for p in recs.problems) == ["duplicate", "duplicate"]


def test_foreign_and_non_record_lines_are_not_adopted(tmp_path):
    rd = _make(tmp_path)
    rd.append(EPISODES_FILE, [_episode("random/s2/e0", 0)], "0123456789ab")
    with open(tmp_path / EPISODES_FILE, "a") as fh:
        fh.write("[1, 2]\n")
    recs = rd.read()
    kinds = sorted(p.reason.split(":")[0] for p in recs.problems)
    assert kinds == ["damaged", "foreign"] and len(recs.episodes) == 3


def test_directory_without_its_config_is_refused_not_relabelled(tmp_path):
    rd = _make(tmp_path)
    (tmp_path / CONFIG_FILE).unlink()
    other = dict(CFG, seed=7)
    with pytest.raises(ConfigError, match="holds records but no config.json"):
        rd.check_or_write_config(other)
    assert not (tmp_path / CONFIG_FILE).exists()


@pytest.mark.parametrize("text", ["", "{", "[]", '{"detector": 1}', "\x00\x01"])
def test_damaged_config_is_one_line(tmp_path, text):
    _make(tmp_path)
    (tmp_path / CONFIG_FILE).write_text(text)
    with pytest.raises(ConfigError) as err:
        RunDir(tmp_path).read()
    assert "\n" not in str(err.value) and "config.json" in str(err.value)


def test_second_writer_fails_naming_the_holder(tmp_path):
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import sys, time
        from grare_sim.rundir import RunDir
        rd = RunDir({str(tmp_path)!r})
        rd.lock()
        print("locked", flush=True)
        time.sleep(60)
    """)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(ConfigError, match=f"in use by another grare-sim process \\(PID {holder.pid}\\)"):
            RunDir(tmp_path).lock()
    finally:
        holder.kill()
        holder.wait()
    rd = RunDir(tmp_path)  # a killed holder's lock is gone with it
    rd.lock()
    rd.unlock()


def test_a_run_recorded_under_other_physics_is_not_resumed(tmp_path):
    from grare_sim.bench.config import BenchConfig

    new = BenchConfig(suite="smoke").to_dict()
    old = {k: v for k, v in new.items() if k != "physics"}  # written before the physics fingerprint
    RunDir(tmp_path).check_or_write_config(old)
    with pytest.raises(ConfigError, match="another configuration \\(physics: None there"):
        RunDir(tmp_path).check_or_write_config(new)
