"""The AP's noise floor: perturbations, per-frame spreads, the paired interval that accounts for
them, and dex-net's degenerate-quadratic rule on a box."""

import numpy as np
import pytest
import trimesh

from grare_sim.evaluate import format_table, noise_floor, paired_with_floor
from grare_sim.labels import graspnet_contacts as C
from grare_sim.labels import graspnet_model as GM
from grare_sim.labels import graspnet_noise as N
from grare_sim.metrics.stats import paired_bootstrap


def test_perturbations_follow_the_seed():
    a, b, c = N.perturbations(5, 3), N.perturbations(5, 3), N.perturbations(5, 4)
    assert a == b and a != c and len(a) == 5
    shifts = np.array([p["shift"] for p in a])
    assert np.all(np.abs(shifts) <= N.MAX_SHIFT) and len({p["seed"] for p in a}) == 5


def test_noise_floor_of_an_order():
    out = noise_floor([10.0, 20.0], [[12.0, 9.0], [20.0, 20.0]])
    assert out["AP_floor_frames"] == [3.0, 0.0]
    # the suite AP: 15 unperturbed, 16 and 14.5 under the perturbations
    assert out["AP_floor"] == pytest.approx(1.5)
    assert out["unstable_frames"] == 0
    assert noise_floor([0.0], [[30.0]])["unstable_frames"] == 1


def test_paired_interval_widens_by_the_floor():
    rng = np.random.default_rng(0)
    nominal = rng.normal(1.0, 1.0, 40)
    same = np.stack([nominal] * 4, axis=1)
    assert paired_with_floor(same)["low"] == pytest.approx(paired_bootstrap(nominal)["low"], abs=0.3)
    noisy = np.concatenate([nominal[:, None], nominal[:, None] + rng.normal(0, 6.0, (40, 3))], axis=1)
    a, b = paired_with_floor(same), paired_with_floor(noisy)
    assert b["high"] - b["low"] > 1.5 * (a["high"] - a["low"])
    assert b["mean"] == pytest.approx(nominal.mean())  # the point estimate stays the unperturbed one
    assert a["floor"] == 0.0 and b["floor"] > 5.0
    assert a["beyond_floor"] == pytest.approx(np.mean(nominal != 0)) and b["beyond_floor"] < 0.5


def test_table_carries_the_floor():
    row = {"AP": 30.0, "AP[pad]": 20.0, "AP@0.4": 1.0, "AP@0.8": 1.0, "DS@1": 1.0, "DS@5": 1.0, "DS@10": 1.0,
           "DS@50": 1.0, "Top1": 1.0, "Top50": 1.0, "order_seconds_per_frame": 0.0,
           **noise_floor([30.0], [[27.5, 31.0]])}
    res = {"suite": "x", "frames": 1, "candidates_per_frame": 1.0, "label_seconds_per_frame": 0.0,
           "detect_seconds_per_frame": 0.0, "orders": {"detector": row}, "noise_floor": {"variants": [{}, {}]}}
    text = format_table(res)
    assert "+-floor" in text and "   3.50" in text and "2 perturbed relabellings" in text


def test_degenerate_rule_decides_face_to_face_grasps_on_a_box():
    """Across the flat faces of a box the fitted quadratic is straight to the SDF's precision: dex-net's
    |a| < 1e-10 rule rejects many contacts, and turning it off finds them."""
    box = trimesh.creation.box(extents=[0.05, 0.035, 0.03])
    model = GM.graspnet_model(box, disk_cache=False)
    rng = np.random.default_rng(4)
    axes = np.array([0.0, 1.0, 0.0]) + rng.normal(0, 0.1, (60, 3))
    centres = rng.uniform(-0.01, 0.01, (60, 3))
    widths = np.full(60, 0.06)
    on = C.force_closure_mu(model, centres, axes, widths)
    off = C.force_closure_mu(model, centres, axes, widths, min_a=0.0)
    assert np.isfinite(off).sum() > np.isfinite(on).sum() + 5
    assert np.all(np.isfinite(off) | ~np.isfinite(on))  # the rule only ever removes contacts here


def test_paired_offline_uses_the_variants_of_both_orders():
    from grare_sim.evaluate import paired_offline

    def order(ap, var):
        return {"AP_frames": ap, "AP_variants_frames": var, "DS1_frames": [0.0] * 4, "Top1_frames": [0.0] * 4}

    res = {"frame_scenes": [1, 1, 2, 2],
           "orders": {"detector": order([10.0, 20.0, 30.0, 40.0], [[10.0, 10.0]] * 2 + [[30.0, 30.0], [40.0, 40.0]]),
                      "grare": order([15.0, 25.0, 35.0, 45.0], [[5.0, 25.0]] * 2 + [[35.0, 35.0], [45.0, 45.0]])}}
    ap = paired_offline([res], seed=0)["grare"]["AP"]
    # scene 1: +5 unperturbed, -5 and +15 under the variants (spread 20); scene 2: +5 throughout
    assert ap["mean"] == 5.0 and ap["floor"] == pytest.approx(10.0) and ap["beyond_floor"] == 0.5
    assert ap["low"] < 5.0 < ap["high"]
