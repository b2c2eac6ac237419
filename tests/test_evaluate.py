"""``grare-sim eval`` end to end on the smoke suite: the JSON figures and the model-card record."""

from __future__ import annotations

import json

import pytest
import torch

from grare_sim.cli import build_parser
from grare_sim.errors import ConfigError
from grare_sim.rerank.checkpoint import save_checkpoint
from grare_sim.rerank.config import GraReConfig
from grare_sim.rerank.model import GraReModel

#: A small untrained network: the test checks the plumbing, not the ranking.
TINY = dict(feature_dim=32, candidate_hidden=32, point_mlp=(16, 16), local_hidden=32, fusion_hidden=32,
            object_dim=16, object_point_mlp=(8, 16), dropout=0.0)


@pytest.fixture
def tiny_checkpoint(tmp_path):
    torch.manual_seed(0)
    path = save_checkpoint(tmp_path / "grare-antipodal.pt", GraReModel(GraReConfig(**TINY)).eval(),
                           meta={"variant": "full", "dataset": {"detector": "antipodal", "frames": 8}})
    path.with_suffix(".md").write_text("# an older card\n\n## Notes\n\nwritten by hand\n\n## Config\n\n{}\n")
    return path


def test_eval_writes_figures_and_records_test_ap_in_the_card(tiny_checkpoint, tmp_path, capsys):
    out = tmp_path / "eval.json"
    p = build_parser()
    args = p.parse_args(["eval", "--suite", "smoke", "--frames", "2", "--orders", "detector,grare,oracle",
                         "--lams", "0,1", "--checkpoint", str(tiny_checkpoint), "--json", str(out), "--card",
                         "--quiet"])
    assert args.func(args) == 0
    printed = capsys.readouterr().out
    assert "suite smoke: 2 frames" in printed and "wrote the test AP into" in printed
    payload = json.loads(out.read_text())
    res = payload["suites"][0]
    from grare_sim.orders.grare import weights_fingerprint
    from grare_sim.rerank.checkpoint import load_checkpoint

    # the JSON names the weights GraRe scored with (the sweep's variants share them)
    assert payload["weights"] == {"grare": weights_fingerprint(load_checkpoint(tiny_checkpoint)[0])}
    assert payload["checkpoints"] == {"grare": str(tiny_checkpoint)}
    assert res["suite"] == "smoke" and res["frames"] == 2 and res["candidates_per_frame"] > 0
    rows = res["orders"]
    assert set(rows) == {"detector", "grare", "oracle", "grare@0", "grare@1"}
    for row in rows.values():
        assert 0.0 <= row["AP"] <= 100.0 and 0.0 <= row["DS@1"] <= 100.0
    assert rows["grare@0"]["AP"] == rows["detector"]["AP"]  # lambda 0 is the detector's order
    assert rows["grare@1"]["AP"] == rows["grare"]["AP"]  # the default lambda is 1
    assert rows["oracle"]["AP"] >= rows["detector"]["AP"]
    card = tiny_checkpoint.with_suffix(".md").read_text()
    assert "## Test AP" in card and "| split | detector | grare | oracle | gap closed |" in card
    assert f"| smoke | {rows['detector']['AP']:.2f} | {rows['grare']['AP']:.2f} | {rows['oracle']['AP']:.2f} |" in card
    assert "| split | grare@0 | grare@1 |" in card  # the lambda sweep has its own table
    assert "grare-sim eval --detector antipodal --suite smoke --frames 2" in card
    assert "## Notes\n\nwritten by hand\n" in card  # hand-written notes survive the rewrite
    assert "an older card" not in card and "| Detector (frozen) | antipodal |" in card
    # the default masks are the own segmenter's, and every output says so
    assert json.loads(out.read_text())["masks"] == "own" and res["masks"] == "own" and "--masks own" in card
    assert "GraRe masks: own" in printed and "segmentation included" in printed
    # GraRe's order time holds its segmentation (the paper's latency counts it)
    g = rows["grare"]
    assert 0.0 < g["segment_seconds_per_frame"] < g["order_seconds_per_frame"]
    assert "segment_seconds_per_frame" not in rows["detector"]


def test_eval_card_needs_the_grare_order(tiny_checkpoint):
    p = build_parser()
    args = p.parse_args(["eval", "--suite", "smoke", "--frames", "1", "--orders", "detector,oracle", "--card",
                         "--checkpoint", str(tiny_checkpoint)])
    with pytest.raises(ConfigError) as err:
        args.func(args)
    assert "add grare to --orders" in str(err.value) and "\n" not in str(err.value)


def test_shipped_checkpoints_load_and_carry_their_measured_cards():
    from grare_sim.paths import POLICIES
    from grare_sim.rerank.checkpoint import checkpoint_meta, load_checkpoint
    from grare_sim.rerank.model import count_parameters

    shipped = sorted(POLICIES.rglob("*.pt"))
    assert POLICIES / "grare-antipodal.pt" in shipped
    for ck in shipped:
        model, cfg = load_checkpoint(ck)
        meta = checkpoint_meta(ck)
        card = ck.with_suffix(".md").read_text()
        rel = ck.relative_to(POLICIES.parent)
        assert f"| Checkpoint | {rel} |" in card and f"| Variant | {meta['variant']} |" in card, ck
        assert f"| Trainable parameters | {count_parameters(model)} |" in card, ck
        assert "## Test AP" in card and f"--out {rel}" in card, ck  # measured, and reproducible as named


def test_offline_paired_statistics_average_frames_per_scene_then_bootstrap_scenes():
    from grare_sim.evaluate import format_table, paired_offline

    def order(ap, top1):
        return {"AP_frames": ap, "DS1_frames": [100.0 * t for t in top1], "Top1_frames": top1}

    res = {"suite": "x", "frames": 4, "frame_scenes": [1, 1, 2, 2],
           "orders": {"detector": order([10.0, 20.0, 30.0, 40.0], [0.0, 0.0, 1.0, 0.0]),
                      "grare": order([15.0, 25.0, 35.0, 45.0], [1.0, 0.0, 1.0, 1.0])}}
    p = paired_offline([res], seed=0)
    assert p["units"] == 2
    ap = p["grare"]["AP"]
    assert ap["mean"] == ap["low"] == ap["high"] == 5.0 and ap["significant"] and ap["positive"] == 1.0
    top = p["grare"]["Top1"]  # scene 1: +50 pts, scene 2: +50 pts
    assert top["mean"] == 50.0 and p["grare"]["DS@1"]["mean"] == 50.0
    pooled = paired_offline([res, dict(res, suite="y")], seed=0)
    assert pooled["units"] == 4
    res["paired"] = p
    for k in ("AP", "AP[pad]", "AP@0.4", "AP@0.8", "DS@5", "DS@10", "DS@50", "Top50"):
        for o in res["orders"].values():
            o[k] = 0.0
    for o in res["orders"].values():
        o["DS@1"], o["Top1"] = 0.0, 0.0
    res.update(candidates_per_frame=1.0, label_seconds_per_frame=0.0, detect_seconds_per_frame=0.0)
    text = format_table(res)
    assert "paired against the detector order over 2 scenes" in text and "+5.00 pts" in text


def test_a_new_order_reaches_the_card_and_roles_come_from_the_policies(tmp_path):
    """No order is dropped from the card for its name; the gap column names the orders it uses."""
    from grare_sim.evaluate import ap_by_split, gap_roles, upper_bound
    from grare_sim.orders import make_order
    from grare_sim.rerank.checkpoint import write_model_card

    res = [{"suite": s, "orders": {"theirs": {"AP": 30.0 + i}, "detector": {"AP": 20.0}, "oracle": {"AP": 60.0},
                                   "theirs@0.5": {"AP": 25.0}}} for i, s in enumerate(("seen", "novel"))]
    ap = ap_by_split(res, {"theirs": {"AP": 30.5}, "detector": {"AP": 20.0}, "oracle": {"AP": 60.0},
                           "theirs@0.5": {"AP": 25.0}})
    assert list(ap["seen"]) == ["detector", "theirs", "oracle", "theirs@0.5"]  # the baseline first, then as asked
    assert ap["Average"]["theirs"] == 30.5
    orders = {"detector": make_order("detector"), "oracle": make_order("oracle"), "theirs": make_order("random")}
    assert upper_bound(orders) == "oracle"
    roles = gap_roles(orders, "theirs")
    assert roles == {"baseline": "detector", "order": "theirs", "upper_bound": "oracle"}
    card = write_model_card(tmp_path / "c.md", {"test_ap": ap, "test_ap_gap": roles}).read_text()
    assert "| split | detector | theirs | oracle | gap closed |" in card
    assert "| seen | 20.00 | 30.00 | 60.00 | 25.0 % |" in card and "| split | theirs@0.5 |" in card
    assert gap_roles({"detector": orders["detector"], "theirs": orders["theirs"]}, "theirs") is None
    card = write_model_card(tmp_path / "d.md", {"test_ap": ap}).read_text()
    assert "| split | detector | theirs | oracle |\n" in card  # no roles, no gap column
