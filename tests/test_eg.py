"""EconomicGrasp port: layout, checkpoint loading, the detector end to end, parity fixtures."""

from pathlib import Path

import numpy as np
import pytest
import torch

from grare_sim.detectors import eg as EG
from grare_sim.detectors import upstream_weights as UW
from grare_sim.detectors.base import make_detector, validate_candidates
from grare_sim.errors import CheckpointError, DetectorError
from grare_sim.nets import economicgrasp as N

FIXTURES = Path(__file__).parent / "fixtures" / "eg"
NARROW = dict(seed_feat_dim=32, init_dim=8, planes=(8, 16, 32, 64, 24, 24, 24, 24), m_point=64)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _official(state: dict, head: str = "view") -> dict:
    """Our state dict under the published names (``rotation.`` before July 2024)."""
    return {("rotation." + k[5:] if head == "rotation" and k.startswith("view.") else k): v for k, v in state.items()}


def _random_model(seed=0, graspable_bias=(-4.0, 4.0, 4.0), **widths):
    model = N.EconomicGrasp(**widths).eval()
    state = N.random_state_dict(model.state_dict(), seed)
    state["graspable.conv_graspable.bias"] = torch.tensor(graspable_bias)  # every point graspable
    state["grasp_head.conv_width.weight"].zero_()  # every width 1.2 * 0.5 / 10 = 6 cm (random ones clip to 0)
    state["grasp_head.conv_width.bias"] = torch.tensor([0.5])
    model.load_state_dict(state, strict=True)
    return model


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """A random-weight checkpoint at upstream's widths, saved as the published files are."""
    path = tmp_path_factory.mktemp("eg") / "economicgrasp_realsense.tar"
    torch.save({"epoch": 10, "model_state_dict": _official(_random_model().state_dict())}, path)
    return path


def test_upstream_widths_give_the_published_parameter_count():
    model = N.EconomicGrasp()
    state = model.state_dict()
    assert N.count_parameters(model) == 15_750_238  # upstream economicgrasp(seed_feat_dim=512)
    assert N.count_parameters(model.backbone) == 14_646_816
    assert len(state) == 260
    assert state["backbone.conv0p1s1.kernel"].shape == (125, 3, 32)  # [K^3, in, out]
    assert state["backbone.final.kernel"].shape == (192, 512) and state["backbone.final.bias"].shape == (1, 512)
    assert state["backbone.block5.0.downsample.0.kernel"].shape == (320, 192)
    assert state["view.conv2.weight"].shape == (300, 512, 1)
    assert state["cy_group.mlps.layer0.conv.weight"].shape == (256, 515, 1, 1)
    assert state["grasp_head.global_interaction_module.msa.linears.3.weight"].shape == (64, 64)


def test_random_state_is_per_name_and_seeded():
    ref = N.EconomicGrasp(**NARROW).state_dict()
    a = N.random_state_dict(ref, 3)
    b = N.random_state_dict(dict(reversed(list(ref.items()))), 3)
    assert all(torch.equal(a[k], b[k]) for k in ref)
    c = N.random_state_dict(ref, 4)
    assert not torch.equal(a["backbone.conv0p1s1.kernel"], c["backbone.conv0p1s1.kernel"])


@pytest.mark.parametrize("head", ["view", "rotation"])
def test_checkpoint_loads_by_name_under_both_head_names(tmp_path, head):
    src = _random_model(seed=1, **NARROW)
    path = tmp_path / "ck.tar"
    torch.save({"epoch": 3, "model_state_dict": _official(src.state_dict(), head)}, path)
    dst = N.EconomicGrasp(**NARROW)
    EG.load_checkpoint(dst, path)
    for k, v in src.state_dict().items():
        assert torch.equal(dst.state_dict()[k], v), k


def test_checkpoint_that_does_not_match_fails_in_one_line(tmp_path):
    state = _official(N.EconomicGrasp(**NARROW).state_dict())
    state.pop("grasp_head.conv_score.bias")
    state["extra.weight"] = torch.zeros(1)
    path = tmp_path / "bad.tar"
    torch.save({"model_state_dict": state}, path)
    with pytest.raises(CheckpointError) as err:
        EG.load_checkpoint(N.EconomicGrasp(**NARROW), path)
    msg = str(err.value)
    assert "\n" not in msg and "extra.weight" in msg and "grasp_head.conv_score.bias" in msg


def _eg_weights_dir() -> Path:
    """Where the adapter looks for EG's published files (``weights/`` or ``weights/eg/``)."""
    try:
        return UW.weights_dir(EG.WEIGHTS.detector)
    except TypeError:  # the adapter's folder takes no detector name
        return UW.weights_dir()


def test_missing_weights_name_the_file_the_page_and_the_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("GRARE_SIM_CACHE", str(tmp_path / "cache"))
    with pytest.raises(DetectorError) as err:
        make_detector("eg")
    msg = str(err.value)
    assert "\n" not in msg and "economicgrasp_realsense.tar" in msg and EG.WEIGHTS.page in msg
    where = _eg_weights_dir() / "economicgrasp_realsense.tar"
    assert str(tmp_path / "cache") in str(where) and str(where) in msg and "checkpoint=PATH" in msg
    with pytest.raises(DetectorError, match="economicgrasp_kinect.tar"):
        make_detector("eg", camera="kinect")
    with pytest.raises(DetectorError, match="does not exist"):
        make_detector("eg", checkpoint=str(tmp_path / "nope.tar"))


def test_decode_follows_upstream_pred_decode():
    M = 5
    end = {"xyz_graspable": torch.rand(1, M, 3), "grasp_score_pred": torch.zeros(1, 6, M),
           "grasp_angle_pred": torch.zeros(1, 13, M), "grasp_depth_pred": torch.zeros(1, 5, M),
           "grasp_width_pred": torch.tensor([[[-1.0, 0.5, 0.7, 1.0, 5.0]]]),
           "grasp_top_view_xyz": torch.tensor([[[0.0, 0.0, 1.0]] * M])}
    end["grasp_score_pred"][0, 5] = 1.0  # class "1.0" logit 1 -> score 1.0
    end["grasp_angle_pred"][0, 3] = 1.0  # angle index 3 -> pi / 4
    end["grasp_depth_pred"][0, 2] = 1.0  # depth index 2 -> 3 cm
    g = N.decode(end)
    assert g.shape == (M, 17)
    np.testing.assert_allclose(g[:, 0], 1.0)
    np.testing.assert_allclose(g[:, 1], [0.0, 0.06, 0.084, 0.1, 0.1], atol=1e-7)  # 1.2 * w / 10, in [0, 0.1]
    np.testing.assert_allclose(g[:, 2], 0.02)
    np.testing.assert_allclose(g[:, 3], 0.03, atol=1e-7)
    R = g[:, 4:13].reshape(M, 3, 3)
    np.testing.assert_allclose(R[:, :, 0], [[0.0, 0.0, -1.0]] * M, atol=1e-6)  # approach = -view
    np.testing.assert_allclose(np.einsum("kij,kil->kjl", R, R), np.broadcast_to(np.eye(3), (M, 3, 3)), atol=1e-6)
    # a rotation by pi/4 about the approach from the view's zero-angle frame
    R0 = N.viewpoint_to_matrix(torch.tensor([[0.0, 0.0, -1.0]]), torch.zeros(1))[0].numpy()
    c = np.cos(np.pi / 4)
    np.testing.assert_allclose(R[0], R0 @ np.array([[1, 0, 0], [0, c, -c], [0, c, c]]), atol=1e-6)
    np.testing.assert_allclose(g[:, 13:16], end["xyz_graspable"][0].numpy())
    np.testing.assert_allclose(g[:, 16], -1.0)


def test_views_are_the_fibonacci_lattice():
    v = N.grasp_views(300).numpy()
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(v[0], [np.sqrt(1 - (1 / 300 - 1) ** 2), 0.0, 1 / 300 - 1], atol=1e-6)


def test_detector_runs_on_a_frame_and_gives_2f85_candidates(checkpoint):
    from grare_sim.detectors.base import synthetic_tabletop_frame

    det = make_detector("eg", checkpoint=str(checkpoint), max_candidates=50, threads=1)
    frame = synthetic_tabletop_frame()
    cands = det.detect(frame)
    assert 0 < len(cands) <= 50
    clean, rejected = validate_candidates(cands)
    assert rejected == {} and len(clean) == len(cands)
    np.testing.assert_allclose(cands.widths, 0.06, atol=1e-6)
    assert np.all(np.diff(cands.scores) <= 0)
    np.testing.assert_array_equal(cands.detector_rank, np.arange(len(cands)))
    assert set(np.round(cands.depths, 6)) <= {0.01, 0.02, 0.03, 0.04}
    again = det.detect(frame)  # same seed, same frame: same grasps
    np.testing.assert_array_equal(again.translations, cands.translations)


def test_no_graspable_point_gives_no_candidates(tmp_path):
    model = _random_model(graspable_bias=(4.0, -4.0, -4.0), **NARROW)
    pts = torch.rand(500, 3) * 0.1 + torch.tensor([0.0, 0.0, 0.4])
    assert model(pts) is None


# --- parity with upstream (fixtures recorded by benchmarks/parity_eg.py) --------------------------

def _fixture_files():
    return sorted(FIXTURES.glob("*.npz"))


def _run_fixture(fx):
    widths = dict(seed_feat_dim=int(fx["seed_feat_dim"]), init_dim=int(fx["init_dim"]),
                  planes=tuple(int(p) for p in fx["planes"]), m_point=int(fx["m_point"]))
    model = N.EconomicGrasp(**widths).eval()
    state = N.random_state_dict(_official(model.state_dict()), int(fx["weight_seed"]))
    state["graspable.conv_graspable.bias"] = torch.from_numpy(fx["graspable_bias"])
    model.load_state_dict({N.official_rename(k): v for k, v in state.items()}, strict=True)
    stages = {}
    with torch.no_grad():
        end = model(torch.from_numpy(fx["cloud"]), stages)
    return end, stages


def test_fixtures_exist_and_stay_small():
    files = _fixture_files()
    assert {f.name.split("_")[0] for f in files} == {"narrow", "full"}
    assert sum(f.stat().st_size for f in files) < 2_000_000


@pytest.mark.parametrize("path", _fixture_files(), ids=lambda p: p.stem)
def test_every_stage_matches_upstream(path):
    fx = np.load(path)
    end, stages = _run_fixture(fx)

    def close(name, ours):
        ref = fx[name]
        ours = ours[:: int(fx[f"step_{name}"])] if f"step_{name}" in fx.files else ours
        scale = max(1.0, float(np.abs(ref).max()))
        assert ours.shape == ref.shape, name
        assert float(np.abs(ours.astype(np.float64) - ref).max()) <= 1e-5 * scale, name

    from grare_sim.nets.sparse import pack_keys

    for name, t in stages.items():
        order = torch.argsort(pack_keys(t.C))
        step = int(fx[f"step_stage_{name}"]) if f"step_stage_{name}" in fx.files else 1
        np.testing.assert_array_equal(t.C[order][::step].numpy(), fx[f"coords_{name}"])
        close(f"stage_{name}", t.F[order].numpy())
    close("objectness_score", end["objectness_score"][0].numpy().T)
    close("graspness_score", end["graspness_score"][0].numpy().reshape(-1, 1))
    close("xyz_graspable", end["xyz_graspable"][0].numpy())
    np.testing.assert_array_equal(end["grasp_top_view_inds"][0].numpy().reshape(-1, 1), fx["grasp_top_view_inds"])
    close("view_score", end["view_score"][0].numpy())
    close("group_features", end["group_features"][0].numpy().T)
    for k in ("grasp_angle_pred", "grasp_depth_pred", "grasp_width_pred", "grasp_score_pred"):
        close(k, end[k][0].numpy().T)
    close("grasps", N.decode(end))


# --- the CLI end to end on a random-weight checkpoint ---------------------------------------------

def test_cli_eval_and_one_bench_cycle_with_eg(checkpoint, tmp_path, capsys):
    """The published-layout file given as --detector-kwargs checkpoint=PATH (no weights folder)."""
    import json

    from grare_sim.cli import main

    kw = ["--detector-kwargs", f"checkpoint={checkpoint},threads=1"]
    out = tmp_path / "eval.json"
    assert main(["eval", "--detector", "eg", "--suite", "smoke", "--frames", "1", "--orders", "detector,oracle",
                 *kw, "--json", str(out), "--quiet"]) == 0
    payload = json.loads(out.read_text())
    assert payload["detector_kwargs"] == {"checkpoint": str(checkpoint), "threads": 1}
    res = payload["suites"][0]
    assert res["frames"] == 1 and res["candidates_per_frame"] > 0
    run = tmp_path / "run"
    assert main(["bench", "--detector", "eg", "--suite", "smoke", "--scenes", "1", "--max-cycles", "1",
                 "--orders", "detector", "--workers", "1", *kw, "--out", str(run), "--quiet"]) == 0
    assert json.loads((run / "config.json").read_text())["detector_kwargs"]["checkpoint"] == str(checkpoint)
    episodes = [json.loads(line) for line in (run / "episodes.jsonl").read_text().splitlines()]
    assert len(episodes) == 1 and episodes[0]["detector"] == "eg" and episodes[0]["cycles"] == 1
