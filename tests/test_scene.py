"""Scene suites: compile, settle, determinism and bad input, in the real simulator."""

import mujoco
import numpy as np
import pytest

import grare_sim  # noqa: F401
from grare_sim.errors import ConfigError
from grare_sim.sim.scene import build_scene
from grare_sim.sim.settle import max_penetration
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
    s100 = load_suite("sim100")
    assert [s100.group(i).difficulty for i in range(1, 101)] == ["easy"] * 20 + ["medium"] * 50 + ["hard"] * 30
    assert s100.split == p10.split == "mixed"  # similar + novel objects: never the training split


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
    with pytest.raises(ConfigError, match="25 objects never fit side by side in the grasping bin"):
        build_scene(recipe(str(crowded), 1, 0), use_cache=False)


def test_unknown_object_id_lists_choices():
    from grare_sim.sim.objects import get_object

    with pytest.raises(ConfigError, match="valid choices"):
        get_object("ycb/999_unicorn")


def test_every_seed_gives_a_scene_recipe():
    """Packed draws that do not fit are re-drawn from the same stream (seeds that failed before)."""
    from grare_sim.bench.worker import scene_seed

    for base in (28, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10):
        for index in (1, 2):
            r = recipe("paper10", index, scene_seed(base, index, 0))
            assert len(r.object_ids) >= 3 and r.mode == "packed"
    assert recipe("paper10", 1, scene_seed(28, 1, 0)) == recipe("paper10", 1, scene_seed(28, 1, 0))


def test_a_packed_layout_that_cannot_be_placed_takes_the_next_draw(monkeypatch):
    from grare_sim.sim import settle as settlemod

    real = settlemod._packed_layout
    calls = []

    def first_fails(scene, rng, restarts=30):
        calls.append(scene.recipe.draw)
        return None if len(calls) == 1 else real(scene, rng, restarts)

    monkeypatch.setattr(settlemod, "_packed_layout", first_fails)
    r = recipe("smoke", 1, 0)
    s = build_scene(r, use_cache=False)
    assert calls == [0, 1] and s.recipe.draw == 1
    assert s.recipe == recipe("smoke", 1, 0, skip=1)


def test_malformed_suite_files_are_one_line(tmp_path):
    bad = {
        "scenes-as-strings": 'split="seen"\n[[groups]]\ndifficulty="easy"\nscenes=["1"]\ncount=[1,2]\nmode="pile"\n',
        "unknown-key": 'split="seen"\n[[groups]]\ndifficulty="easy"\nscnes=[1,2]\ncount=[1,2]\nmode="pile"\n',
        "group-not-table": 'split="seen"\ngroups=[1]\n',
        "no-groups": 'split="seen"\ngroups=[]\n',
        "bool-count": 'split="seen"\n[[groups]]\ndifficulty="easy"\nscenes=[1,2]\ncount=[true,2]\nmode="pile"\n',
        "sources-string": 'split="seen"\nsources="ycb"\n[[groups]]\ndifficulty="easy"\nscenes=[1,2]\ncount=[1,2]\n'
                          'mode="pile"\n',
        "binary": "\xff\xfe",
    }
    for name, text in bad.items():
        p = tmp_path / f"{name}.toml"
        p.write_bytes(text.encode("latin-1"))
        with pytest.raises(ConfigError) as err:
            load_suite(str(p))
        assert "\n" not in str(err.value), name


def test_env_reset_on_a_seed_whose_first_packed_draw_does_not_fit():
    import gymnasium as gym

    env = gym.make("GraRePick-v0")
    _, info = env.reset(seed=27)  # paper10 scene 1: its first draw cannot be packed
    assert info["scene"]["index"] == 1 and len(info["scene"]["objects"]) >= 3
    env.close()
