"""What moves the official AP between grare-sim's object models and the ones the reference's own tools
build from the meshes (``benchmarks/graspnet_crosscheck.py``, independent check), measured on the
frame-order farthest outside its floor (test-novel s001, detector order): a contact that dex-net's
degenerate-quadratic rule accepts on one SDF and rejects on the other, the two SDFs agreeing to the
last digit SDFGen writes. The values are the evaluator's own, recorded on that frame (no graspnetAPI
needed here)."""

import numpy as np

from grare_sim.labels import graspnet_contacts as C

# three consecutive points of the closing jaw's line of action (grid coordinates) across a flat face
# of proc/superquadric/34, and the trilinear SDF there [m]: on grare-sim's model, on SDFGen's
LINE = np.array([[33.15614416828359, 21.05661405072815, 40.39246952029756],
                 [33.58144382248542, 21.325849032268493, 40.475464681424754],
                 [34.00674347668725, 21.59508092699509, 40.55846061425539]])
SDF_OURS = (0.0002869696613887241, -0.00011257110579139255, -0.0005121114556556881)
SDF_SDFGEN = (0.00028696929626082586, -0.00011257097665237655, -0.0005121112780736202)
# where the evaluator (graspnetAPI 1.2.11, Sdf3D.find_zero_crossing_quadratic) put the crossing on ours;
# on SDFGen's it found none
OFFICIAL_ZC_OURS = np.array([33.46161507, 21.24999171, 40.45208068])


def _crossing(values, min_a=C.ZC_MIN_A):
    x = [LINE[i][None] for i in range(3)]
    zc, ok = C._zero_crossing(x[0], np.array([values[0]]), x[1], np.array([values[1]]), x[2],
                              np.array([values[2]]), min_a)
    return zc[0], bool(ok[0])


def test_the_two_sdfs_agree_to_the_file_digits():
    """SDFGen writes 6 significant digits: both profiles agree to within one unit of the last."""
    for a, b in zip(SDF_OURS, SDF_SDFGEN):
        assert abs(a - b) <= 1e-6 * abs(a) * 2


def test_the_profile_is_linear_to_rounding():
    """Across a flat face the SDF is linear: the fitted quadratic's a (dex-net's parameter along the line,
    its first coordinate) is rounding noise, and falls on either side of the 1e-10 threshold."""
    v = (LINE[1] - LINE[0]) / np.linalg.norm(LINE[1] - LINE[0])
    t = (LINE - LINE[0])[:, 0] / v[0]
    for values, above in ((SDF_OURS, True), (SDF_SDFGEN, False)):
        a = np.linalg.solve(np.stack([t**2, t, np.ones(3)], axis=1), np.array(values))[0]
        assert abs(a) < 1e-8
        assert (abs(a) >= C.ZC_MIN_A) == above


def test_the_rule_alone_decides_the_contact():
    """The evaluator's zero crossing as grare-sim computes it: found on our SDF where the evaluator found
    it, rejected on SDFGen's; with the rule off, both find the same crossing."""
    zc, ok = _crossing(SDF_OURS)
    assert ok and np.allclose(zc, OFFICIAL_ZC_OURS, atol=1e-7)
    assert not _crossing(SDF_SDFGEN)[1]
    zc0, ok0 = _crossing(SDF_SDFGEN, min_a=0.0)
    assert ok0 and np.allclose(zc0, zc, atol=1e-5)
