"""Procedural families: each draws all its randomness from the Generator it is given."""

from __future__ import annotations

import numpy as np
import trimesh

from grare_sim.sim.objects.library import FAMILIES
from grare_sim.sim.objects.mesh import _manifold_to_trimesh, _to_manifold


# --------------------------------------------------------------------------- procedural families
# Sizes in metres. Each family guarantees one horizontal extent (x) in
# 20..75 mm, so a 2F-85 (85 mm) closes across it, and a height in 20..150 mm.


def _uniform_mm(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi)) / 1000.0


def _fit_extents(mesh: trimesh.Trimesh, extents) -> trimesh.Trimesh:
    """Scale each axis so that the bbox is exactly ``extents``."""
    mesh.vertices = (mesh.vertices - mesh.bounds.mean(0)) * (np.asarray(extents) / mesh.extents)
    return mesh


def _box(rng: np.random.Generator) -> trimesh.Trimesh:
    size = [_uniform_mm(rng, 20, 75), _uniform_mm(rng, 20, 130), _uniform_mm(rng, 20, 150)]
    return trimesh.creation.box(extents=size)


def _cylinder(rng: np.random.Generator) -> trimesh.Trimesh:
    d, h = _uniform_mm(rng, 20, 75), _uniform_mm(rng, 20, 150)
    return trimesh.creation.cylinder(radius=d / 2, height=h, sections=48)


def _ellipsoid_extents(rng: np.random.Generator):
    return [_uniform_mm(rng, 20, 75), _uniform_mm(rng, 20, 110), _uniform_mm(rng, 20, 120)]


def _ellipsoid(rng: np.random.Generator) -> trimesh.Trimesh:
    size = _ellipsoid_extents(rng)
    return _fit_extents(trimesh.creation.icosphere(subdivisions=3), size)


def _superquadric(rng: np.random.Generator) -> trimesh.Trimesh:
    """Superellipsoid ``(|x|^(2/e2) + |y|^(2/e2))^(e2/e1) + |z|^(2/e1) = 1``.

    Exponents 0.3..1.6 (<= 2) keep it convex. It is star-shaped, so pushing
    each icosphere vertex radially onto the surface gives a valid mesh.
    """
    size = _ellipsoid_extents(rng)
    e1, e2 = rng.uniform(0.3, 1.6, size=2)
    sphere = trimesh.creation.icosphere(subdivisions=4)
    d = np.abs(sphere.vertices)
    f = (d[:, 0] ** (2 / e2) + d[:, 1] ** (2 / e2)) ** (e2 / e1) + d[:, 2] ** (2 / e1)
    sphere.vertices = sphere.vertices * (f ** (-e1 / 2))[:, None]  # f is homogeneous of degree 2/e1
    return _fit_extents(sphere, size)


def _blob(rng: np.random.Generator) -> trimesh.Trimesh:
    """Icosphere with a random radial displacement: a sum of 6 plane waves.

    Frequencies 2.5..5 rad per unit radius and amplitudes 0.2..0.35 make about
    two thirds of the blobs concave enough (hull ratio >= 1.15) for coacd;
    the radius stays >= 0.3, so the surface is star-shaped and never folds.
    """
    size = [_uniform_mm(rng, 25, 75), _uniform_mm(rng, 25, 110), _uniform_mm(rng, 20, 110)]
    sphere = trimesh.creation.icosphere(subdivisions=3)
    d = sphere.vertices
    waves = rng.normal(size=(6, 3))
    waves *= rng.uniform(2.5, 5.0, size=(6, 1)) / np.linalg.norm(waves, axis=1, keepdims=True)
    phase = rng.uniform(0, 2 * np.pi, size=6)
    amp = rng.uniform(0.2, 0.35)
    noise = np.sin(d @ waves.T + phase).sum(axis=1) / np.sqrt(3.0)  # unit variance
    sphere.vertices = d * (1.0 + amp * np.clip(noise, -2.0, 2.0))[:, None]
    return _fit_extents(sphere, size)


def _revolve(profile: list[tuple[float, float]], sections: int = 48) -> trimesh.Trimesh:
    """Solid of revolution about z of a closed (radius, z) profile whose ends lie on the axis."""
    mesh = trimesh.creation.revolve(np.asarray(profile, dtype=np.float64), sections=sections)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def _cup(rng: np.random.Generator) -> trimesh.Trimesh:
    """Open cup: a revolved wall profile; half of them are straight mugs with a handle.

    Tapered cups have no handle, so a handle never pokes through a slanted
    wall into the cavity.
    """
    radius = _uniform_mm(rng, 40, 70) / 2
    height = _uniform_mm(rng, 50, 120)
    wall, bottom = _uniform_mm(rng, 2.5, 4.5), _uniform_mm(rng, 3, 6)
    handle = bool(rng.random() < 0.5)
    top = radius if handle else min(radius * rng.uniform(1.0, 1.2), 0.0375)
    profile = [(0.0, 0.0), (radius, 0.0), (top, height), (top - wall, height),
               (radius - wall, bottom), (0.0, bottom)]
    cup = _revolve(profile)
    if not handle:
        return cup
    return _add_handle(cup, radius, height, wall, rng)


def _add_handle(cup: trimesh.Trimesh, radius: float, height: float, wall: float,
                rng: np.random.Generator) -> trimesh.Trimesh:
    """Union a half torus on the +x side of a straight cup (manifold3d boolean)."""
    tube = _uniform_mm(rng, 3, 5)
    ring = min(height * rng.uniform(0.25, 0.35), height / 2 - tube - 0.004, 0.02)
    torus = trimesh.creation.torus(ring, tube, major_sections=32, minor_sections=12)
    torus.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))  # ring in xz
    torus.apply_translation([radius + 0.25 * ring, 0.0, height / 2])  # sticks out <= 30 mm
    # keep only the part outside the cavity: x >= radius - wall / 2, inside the wall
    handle = _to_manifold(torus).trim_by_plane((1.0, 0.0, 0.0), radius - wall / 2)
    return _manifold_to_trimesh(_to_manifold(cup) + handle)


def _bowl(rng: np.random.Generator) -> trimesh.Trimesh:
    """Bowl: flat foot, walls flaring as (z/H)^p, constant horizontal wall thickness."""
    rim = _uniform_mm(rng, 50, 75) / 2
    height = _uniform_mm(rng, 20, 45)
    wall, bottom = _uniform_mm(rng, 2.5, 4.0), _uniform_mm(rng, 3, 5)
    foot = rim * rng.uniform(0.35, 0.6)
    power = rng.uniform(0.4, 0.8)
    z = np.linspace(0.0, 1.0, 12) ** 1.5 * height  # denser near the foot, where it curves most
    outer = foot + (rim - foot) * (z / height) ** power
    inner_z = z[z > bottom + 0.001]  # a ring closer than 1 mm to the floor collapses into slivers
    inner = foot + (rim - foot) * (inner_z / height) ** power - wall
    inner_bottom = foot + (rim - foot) * (bottom / height) ** power - wall
    profile = ([(0.0, 0.0)] + list(zip(outer, z)) + list(zip(inner[::-1], inner_z[::-1]))
               + [(inner_bottom, bottom), (0.0, bottom)])
    return _revolve(profile)


_GENERATORS = {"box": _box, "cylinder": _cylinder, "ellipsoid": _ellipsoid, "superquadric": _superquadric,
               "blob": _blob, "cup": _cup, "bowl": _bowl}
#: Bump a family's number when its generator changes (rebuilds only that family).
_GENERATOR_VERSION = {**{f: 1 for f in FAMILIES}, "bowl": 2}
