"""Golden references: every layer rebuilt from an empty object cache equals what the reference recorded.

The reference (grare_sim/golden/reference.json) was measured in the locked environment; a lock refresh or
a code change that moves any layer fails here, naming the first layer that moved and its first value.
"""

import copy
import json

import pytest

from grare_sim import doctor


@pytest.fixture(scope="module")
def measured():
    return doctor.measure()


def test_every_layer_equals_the_golden_reference(measured):
    verdicts = doctor.compare(doctor.read_reference(), measured)
    assert list(verdicts) == list(doctor.LAYERS)
    moved = {layer: first for layer, (verdict, first) in verdicts.items() if verdict == "differs"}
    assert not moved, f"layers moved (first difference each): {moved}"


def test_the_reference_covers_one_object_per_family_and_one_episode_per_order():
    from grare_sim.sim.objects import FAMILIES

    ref = doctor.read_reference()["layers"]
    fams = {o.split("/")[1] for o in ref["objects"] if o.startswith("proc/")}
    assert fams == set(FAMILIES) and any(o.startswith("ycb/") for o in ref["objects"])
    assert set(ref["loop"]) == set(doctor.ORDERS) and all(ref["loop"][o]["attempts"] for o in doctor.ORDERS)
    assert ref["detector"]["count"] == len(ref["grare"]["scores"]) > 0


@pytest.mark.parametrize("layer,path,value,first", [
    ("settling", ("qpos0", 3), 1e-6, "qpos0[3]"),
    ("rendering", ("rgb_grid", 5), 3.0, "rgb_grid[5]"),
    ("grare", ("top10",), [0] * 10, "top10[0]"),
    ("loop", ("grare", "attempts", 0, 1), "slip", "grare.attempts[0][1]"),
])
def test_a_moved_layer_is_named_with_its_first_difference(measured, layer, path, value, first):
    got = copy.deepcopy(measured)
    node = got[layer]
    for k in path[:-1]:
        node = node[k]
    if isinstance(value, float):
        node[path[-1]] += value
    else:
        node[path[-1]] = value
    verdicts = doctor.compare(doctor.read_reference(), got)
    assert verdicts[layer][0] == "differs" and verdicts[layer][1].startswith(first), verdicts[layer]
    assert all(v[0] != "differs" for name, v in verdicts.items() if name != layer)


def test_within_tolerance_is_same_but_not_bit_for_bit(measured):
    got = copy.deepcopy(measured)
    got["grare"]["scores"][0] += doctor.TOLERANCE["grare"] / 2
    got["grare"]["bytes"] = "0" * 16
    assert doctor.compare(doctor.read_reference(), got)["grare"] == ("same", None)


def test_doctor_reports_each_layer_and_the_lock(measured, monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(doctor, "measure", lambda progress=None: measured)
    out = tmp_path / "doctor.json"
    assert doctor.main(["--json", str(out)]) == 0
    text = capsys.readouterr().out
    for layer in doctor.LAYERS:
        assert f"\n{layer:<10} same" in text
    assert text.startswith("lock       ") and "every layer is the same" in text
    assert set(json.loads(out.read_text())["verdicts"]) == set(doctor.LAYERS)


def test_doctor_checks_its_json_path_before_measuring(monkeypatch, capsys):
    from grare_sim.cli import main

    monkeypatch.setattr(doctor, "measure", lambda progress=None: pytest.fail("measured before the check"))
    assert main(["doctor", "--json", "/nonexistent/dir/x.json"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "does not exist" in err
