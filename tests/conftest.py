"""Shared fixtures: a cell with one primitive object, built without the object library."""

import grare_sim  # noqa: F401  (first: selects a headless GL backend before mujoco loads)
import mujoco
import numpy as np
import pytest
from grare_sim.sim import robot
from grare_sim.sim.cell import GRASP_BIN, cell_spec
from grare_sim.robots import ur3

# Top-down grasp frame in the world: approach -z, closing +y, height = approach x closing.
R_DOWN = np.stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]], axis=1)


def primitive_cell(kind: str = "box", size=(0.025, 0.025, 0.025), pos=None, density: float = 400.0,
                   extra=None):
    """Compile the cell with one free primitive object; returns (model, data, body_id, geom_ids)."""
    spec = cell_spec()
    for key in list(spec.keys):
        spec.delete(key)
    floor = GRASP_BIN[4]
    if pos is None:
        pos = [0.27, 0.0, floor + size[2] + 0.0005]
    body = spec.worldbody.add_body(name="target", pos=list(pos))
    body.add_freejoint()
    gtype = {"box": mujoco.mjtGeom.mjGEOM_BOX, "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER}[kind]
    body.add_geom(name="target_visual", type=gtype, size=list(size), group=2, contype=0, conaffinity=0,
                  density=0, rgba=[0.9, 0.2, 0.2, 1])
    body.add_geom(name="target_collision", type=gtype, size=list(size), group=3, density=density,
                  friction=[0.8, 0.005, 0.0001])
    if extra is not None:
        extra(spec)
    model = spec.compile()
    data = mujoco.MjData(model)
    qa = [model.joint(j).qposadr[0] for j in robot.ARM_JOINTS]
    data.qpos[qa] = ur3.OBSERVE_Q
    for name, q in zip(robot.ARM_ACTUATORS, ur3.OBSERVE_Q):
        data.ctrl[model.actuator(name).id] = q
    mujoco.mj_forward(model, data)
    geoms = {model.geom("target_visual").id: 0, model.geom("target_collision").id: 0}
    return model, data, model.body("target").id, geoms


def pose(R, p):
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


@pytest.fixture(scope="session")
def ik_solver():
    from grare_sim.planning.ik import IKSolver

    return IKSolver()


@pytest.fixture
def one_torch_thread():
    """One torch thread: on a shared 2-core machine a second thread spins and runs many times slower."""
    import torch

    prev = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(prev)


def strip_dataset_field(out, manifest_key: str, shard_key: str) -> None:
    """Remove a field from a dataset directory's manifest and shards, as written before it existed."""
    import json

    from grare_sim.rerank.shards import write_shard

    man = json.loads((out / "manifest.json").read_text())
    del man[manifest_key]
    (out / "manifest.json").write_text(json.dumps(man))
    for p in out.glob("*.npz"):
        with np.load(p) as z:
            arrays = {k: z[k] for k in z.files if k != shard_key}
        write_shard(p, arrays)
