"""Scene suites: compile, settle, determinism and bad input, in the real simulator."""

import mujoco
import numpy as np
import pytest

import grare_sim  # noqa: F401
from grare_sim.errors import ConfigError
from grare_sim.sim.scene import build_scene, max_penetration
from grare_sim.sim.suites import list_suites, load_suite, recipe


def _step_one_second(scene):
    data = scene.make_data()
    for _ in range(int(1.0 / scene.model.opt.timestep)):
        mujoco.mj_step(scene.model, data)
    return data


def test_shipped_suites():
    names = list_suites()
    for n in ("paper10", "train", "val", "test-seen", "test-similar", "test-novel", "smoke"):
        assert n in names
    p10 = load_suite("paper10")
    assert p10.num_scenes == 10
    assert [p10.group(i).difficulty for i in range(1, 11)] == ["easy"] * 2 + ["medium"] * 5 + ["hard"] * 3


@pytest.mark.parametrize("index", range(1, 11))
def test_paper10_scenes_settle_and_step_without_warnings(index):
    scene = build_scene(recipe("paper10", index, 0))
    assert scene.info["warnings"] == 0
    assert scene.info["max_penetration"] <= 0.001
    data = _step_one_second(scene)
    assert sum(w.number for w in data.warning) == 0
    assert max_penetration(scene.model, data, scene) <= 0.001 + 1e-4


@pytest.mark.parametrize("suite", ["train", "val", "test-seen", "test-similar", "test-novel", "smoke"])
def test_first_scene_of_every_suite_steps_without_warnings(suite):
    scene = build_scene(recipe(suite, 1, 0))
    data = _step_one_second(scene)
    assert sum(w.number for w in data.warning) == 0


def test_same_seed_same_poses_bit_for_bit_and_new_seed_new_scene():
    a = build_scene(recipe("smoke", 2, 5), use_cache=False)
    b = build_scene(recipe("smoke", 2, 5), use_cache=False)
    assert np.array_equal(a.qpos0, b.qpos0)
    c = build_scene(recipe("smoke", 2, 6), use_cache=False)
    assert recipe("smoke", 2, 6).object_ids != recipe("smoke", 2, 5).object_ids or not np.array_equal(
        a.qpos0, c.qpos0)


def test_splits_drive_the_objects_drawn():
    from grare_sim.sim.objects import split_of

    for i in (1, 5, 9):
        assert all(split_of(o) in ("similar", "novel") for o in recipe("paper10", i, 0).object_ids)
        assert all(split_of(o) == "seen" for o in recipe("train", i, 0).object_ids)


def test_bad_input_is_one_clear_line(tmp_path):
    with pytest.raises(ConfigError, match="unknown suite 'nope'; valid choices: .*paper10"):
        load_suite("nope")
    with pytest.raises(ConfigError, match="no scene 11; valid scene indices: 1-10"):
        recipe("paper10", 11, 0)
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'bad'\nsplit = [unclosed\n")
    with pytest.raises(ConfigError, match="malformed suite file"):
        load_suite(str(bad))
    wrong = tmp_path / "wrong.toml"
    wrong.write_text('split = "seen"\n[[groups]]\ndifficulty = "easy"\nscenes = [1, 1]\ncount = [2, 2]\n'
                     'mode = "stacked"\n')
    with pytest.raises(ConfigError, match="unknown mode 'stacked'; valid choices: pile, packed, mixed"):
        load_suite(str(wrong))
    crowded = tmp_path / "crowded.toml"
    crowded.write_text('split = "seen"\nsources = ["proc"]\n[[groups]]\ndifficulty = "hard"\nscenes = [1, 1]\n'
                       'count = [25, 25]\nmode = "packed"\n')
    with pytest.raises(ConfigError, match="do not fit"):
        build_scene(recipe(str(crowded), 1, 0), use_cache=False)


def test_unknown_object_id_lists_choices():
    from grare_sim.sim.objects import get_object

    with pytest.raises(ConfigError, match="valid choices"):
        get_object("ycb/999_unicorn")
