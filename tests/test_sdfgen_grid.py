"""The ``graspnet`` SDF on SDFGen's grid: header and values recorded from dex-net's SDFGen
(``tests/fixtures/sdfgen_prism.json``, written by ``benchmarks/graspnet_crosscheck.py --record-sdfgen``;
no SDFGen needed here)."""

import json
from pathlib import Path

import numpy as np
import trimesh

from grare_sim.labels import graspnet_model as GM

FIXTURE = Path(__file__).parent / "fixtures" / "sdfgen_prism.json"


def _fixture():
    fx = json.loads(FIXTURE.read_text())
    return fx, trimesh.Trimesh(np.array(fx["vertices"]), np.array(fx["faces"]), process=False)


def test_grid_is_sdfgens():
    fx, mesh = _fixture()
    axes, origin, res = GM.sdfgen_grid(mesh.vertices)
    assert axes.shape == tuple([3] + fx["dims"][:1])
    assert origin.tolist() == fx["origin"] and res == fx["dx"]  # bit for bit, as the file states them
    model = GM.graspnet_model(mesh, disk_cache=False)
    assert model.sdf.shape == tuple(fx["dims"]) and model.origin.tolist() == fx["origin"] and model.res == fx["dx"]


def test_grid_centre_is_node_half_dim():
    # SDFGen: origin = centre - dim dx / 2 (half a cell below the symmetric placement centre - (dim - 1) dx / 2)
    box = trimesh.creation.box(extents=[0.05, 0.035, 0.03])
    axes, origin, res = GM.sdfgen_grid(box.vertices)
    assert np.allclose(axes[:, 50], 0.0, atol=1e-9)
    assert np.allclose(axes[0, [5, 95]], [-0.025, 0.025], atol=1e-9)


def test_values_have_sdfgens_precision():
    """Near the surface our values equal SDFGen's to its output precision (6 significant digits: a
    quantum of 1e-9 m below 1 mm), up to its float32 arithmetic."""
    fx, mesh = _fixture()
    model = GM.graspnet_model(mesh, disk_cache=False)
    nodes = np.array(fx["nodes"])
    ours = model.sdf[nodes[:, 0], nodes[:, 1], nodes[:, 2]]
    theirs = np.array(fx["values"])
    d = np.abs(ours - theirs)
    assert np.all(np.sign(ours) == np.sign(theirs))
    assert d.max() < 5e-8 and np.median(d) <= 1e-9
    # stored with the file's 6 significant digits, as dex-net reads it
    assert all(float(f"{v:.6g}") == v for v in ours[:200].tolist())


def test_shifted_grid_moves_by_the_shift():
    fx, mesh = _fixture()
    base = GM.graspnet_model(mesh, disk_cache=False)
    moved = GM.graspnet_model(mesh, disk_cache=False, shift=(0.25, -0.5, 0.1), seed=3)
    assert np.allclose(moved.origin - base.origin, np.array([0.25, -0.5, 0.1]) * base.res, atol=2e-7)  # 6 digits
    assert not np.array_equal(moved.dense, base.dense) and len(moved.dense) == len(base.dense)
    # same surface: the shifted grid's trilinear SDF vanishes at the other model's samples, up to the
    # interpolation's error at edges and corners
    d = np.abs(GM.sdf_at(moved, GM._to_grid(moved, base.dense)))
    assert d.max() < 0.5 * base.res and np.median(d) < 0.05 * base.res
