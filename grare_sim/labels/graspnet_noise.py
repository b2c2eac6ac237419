"""The noise floor of the official AP: what the evaluator's own inputs leave undetermined.

GraspNet's evaluator reads object models built once (SDFGen's grid, a surface scan voxelised at
8 mm) and poses stored as files. Its AP moves under changes of those inputs that it does not
control: where the SDF grid falls on the object (a sub-cell offset), which surface points
were sampled, the float32 rounding of a stored pose. The noise floor of a frame is the spread
(max - min) of its AP over ``NOISE_VARIANTS`` relabellings, each with all three perturbations
drawn afresh, and the unperturbed labels.
"""

from __future__ import annotations

import numpy as np

#: Perturbed relabellings per frame.
NOISE_VARIANTS = 6
#: Largest grid offset [cells] along each axis (a grid origin is known to within half a cell).
MAX_SHIFT = 0.5


def perturbations(n: int = NOISE_VARIANTS, seed: int = 0) -> list:
    """``n`` perturbations, each {'shift': (3,) cells, 'seed': sampling seed}, from ``seed``."""
    rng = np.random.default_rng([int(seed), 2929])
    out = []
    for _ in range(int(n)):
        shift = np.round(rng.uniform(-MAX_SHIFT, MAX_SHIFT, 3), 6)  # rounded: a stable cache key
        out.append({"shift": tuple(float(x) for x in shift), "seed": int(rng.integers(1, 2**31))})
    return out


def perturbed_scene(scene, data, T_world_cam, perturbation: dict):
    """:func:`grare_sim.labels.graspnet.scene_from_sim` with the models rebuilt on a shifted grid and
    re-sampled surface, and the poses rounded to float32."""
    from grare_sim.labels.graspnet import GraspnetScene, scene_from_sim
    from grare_sim.labels.graspnet_model import graspnet_model
    from grare_sim.sim import objects

    gs = scene_from_sim(scene, data, T_world_cam)
    models = [graspnet_model(objects.collision_mesh(a), shift=perturbation["shift"], seed=perturbation["seed"])
              for a in scene.assets]
    poses = gs.poses.astype(np.float32).astype(np.float64)
    return GraspnetScene(gs.object_ids, models, poses, gs.table)


def perturbed_labels(cands, scene, data, T_world_cam, variants: list) -> list:
    """The ``graspnet`` labels of ``cands`` under each perturbation of ``variants``."""
    from grare_sim.labels.graspnet import label_graspnet

    return [label_graspnet(cands, perturbed_scene(scene, data, T_world_cam, p)) for p in variants]


def spread(values) -> float:
    """max - min (0 for fewer than two values)."""
    v = np.asarray(values, dtype=np.float64)
    return float(v.max() - v.min()) if len(v) > 1 else 0.0
