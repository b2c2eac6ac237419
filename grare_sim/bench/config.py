"""A bench run's configuration (:class:`BenchConfig`) and the physics fingerprint it carries."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

from grare_sim.version import __version__
from grare_sim.errors import ConfigError
from grare_sim.loop.config import DEFAULT_LOOP, LoopConfig
from grare_sim.loop.episode import EPISODES, MAX_CYCLES, PAIRED, PROTOCOLS
from grare_sim.detectors.common import DEFAULT_DETECTOR, DEFAULT_MAX_CANDIDATES
from grare_sim.perception import DEFAULT_MASKS
from grare_sim.planning.motion import DEFAULT_PLANNER
from grare_sim.rerank.fusion import DEFAULT_LAM
from grare_sim.robots import DEFAULT_ROBOT
from grare_sim.sim.suites import DEFAULT_SUITE


@dataclass(frozen=True, kw_only=True)
class BenchConfig:
    detector: str = DEFAULT_DETECTOR
    suite: str = DEFAULT_SUITE
    orders: tuple = ("detector", "grare")
    seed: int = 0
    episodes_per_scene: int = 1
    scenes: tuple = ()  # 1-based indices; empty = all scenes of the suite
    planner: str = DEFAULT_PLANNER
    depth_noise: bool = True
    max_candidates: int = DEFAULT_MAX_CANDIDATES
    detector_kwargs: dict = field(default_factory=dict)  # the detector's own options (e.g. checkpoint=PATH)
    checkpoint: str | None = None
    lam: float = DEFAULT_LAM  # paper: 1.0
    masks: str = DEFAULT_MASKS  # GraRe's masks: the RGB-D segmenter (own) or the simulator's (truth, an upper bound)
    rerun: bool = False
    max_cycles: int = MAX_CYCLES  # paper's stopping rule; smaller only for quick checks
    robot: str = DEFAULT_ROBOT  # a registered robot spec (grare_sim.robots)
    version: str = field(default=__version__)
    loop: LoopConfig = DEFAULT_LOOP  # the loop's parameters (--loop KEY=VALUE, --loop-config FILE)
    physics: str = ""  # physics_fingerprint(robot), filled in when empty: a run never mixes physics versions
    weights: dict = field(default_factory=dict)  # order -> fingerprint of its weights (run_bench fills it in)
    suite_sha: str = ""  # the suite file's contents (run_bench fills it in): an edited suite is another run
    environment: dict = field(default_factory=dict)  # packages, GL, SIMD, lock (run_bench fills it in)
    protocol: str = EPISODES  # 'episodes' (the paper's) or 'paired-state' (grare_sim.bench.paired)
    protocol_code: str = ""  # paired-state: a hash of its module (run_bench fills it in), beside ``physics``

    def __post_init__(self) -> None:
        if isinstance(self.loop, dict):  # as config.json stores it
            object.__setattr__(self, "loop", LoopConfig.from_dict(self.loop, source="config loop"))
        if not self.physics:
            object.__setattr__(self, "physics", physics_fingerprint(self.robot))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["orders"], d["scenes"] = list(self.orders), list(self.scenes)
        d["loop"] = self.loop.to_dict()
        return d

    def validate(self) -> None:
        """Every option checked before any file is written (one line each)."""
        from grare_sim.errors import unknown
        from grare_sim.orders import available_orders
        from grare_sim.planning.motion import PLANNERS
        from grare_sim.sim.suites import load_suite

        orders = available_orders()
        if not self.orders:
            raise ConfigError(f"--orders is empty; valid choices: {', '.join(orders)}")
        for o in self.orders:
            if o not in orders:
                raise unknown("order", o, orders)
        if len(set(self.orders)) != len(self.orders):
            raise ConfigError(f"--orders lists an order twice: {','.join(self.orders)}")
        if self.protocol not in PROTOCOLS:
            raise unknown("protocol", self.protocol, PROTOCOLS)
        if self.protocol == PAIRED and len(self.orders) < 2:
            raise ConfigError(f"--protocol {PAIRED} compares orders on the same states: give at least two "
                              f"--orders (e.g. detector,grare), got {','.join(self.orders)}")
        if self.protocol == PAIRED and self.rerun:
            raise ConfigError(f"--rerun records one order's episode: use it with --protocol {EPISODES}")
        if self.planner not in PLANNERS:
            raise unknown("planner", self.planner, PLANNERS)
        from grare_sim.robots import get_robot

        get_robot(self.robot)  # an unknown robot is one line naming the registered ones
        from grare_sim.perception import MASK_PROVIDERS

        if self.masks not in MASK_PROVIDERS:
            raise unknown("mask provider", self.masks, MASK_PROVIDERS)
        if not (isinstance(self.lam, (int, float)) and math.isfinite(self.lam) and 0.0 <= self.lam <= 1.0):
            raise ConfigError(f"--lam must be a number in [0, 1] (the fusion weight), got {self.lam!r}")
        for name, v, lo, hi in (("--episodes-per-scene", self.episodes_per_scene, 1, 1000),
                                ("--max-candidates", self.max_candidates, 1, 1024),
                                ("--max-cycles", self.max_cycles, 1, 1000)):
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise ConfigError(f"{name} must be an integer in {lo}-{hi}, got {v!r}")
        if self.checkpoint is not None and (not isinstance(self.checkpoint, str) or not self.checkpoint.strip()):
            raise ConfigError(f"--checkpoint is empty; name a GraRe checkpoint file, or leave the option out for "
                              f"policies/grare-{self.detector}.pt")
        if not isinstance(self.detector_kwargs, dict):
            raise ConfigError(f"--detector-kwargs must be key=value items, got {self.detector_kwargs!r}")
        for k, v in self.detector_kwargs.items():
            if not isinstance(k, str) or not k.isidentifier():
                raise ConfigError(f"--detector-kwargs key must be a name, got {k!r}")
            if k in ("max_candidates", "seed"):
                raise ConfigError(f"--detector-kwargs cannot set {k!r}: use --{k.replace('_', '-')}")
            if v is not None and not isinstance(v, (str, int, float, bool)):
                raise ConfigError(f"--detector-kwargs {k}= must be a number, true/false, none or text, got {v!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed < 2**31:
            raise ConfigError(f"--seed must be an integer in 0-{2**31 - 1}, got {self.seed!r}")
        suite = load_suite(self.suite)
        if len(set(self.scenes)) != len(self.scenes):
            raise ConfigError(f"--scenes lists a scene twice: {','.join(map(str, self.scenes))}")
        for sc in self.scenes:
            if isinstance(sc, bool) or not isinstance(sc, int) or not 1 <= sc <= suite.num_scenes:
                raise ConfigError(f"suite {self.suite!r} has no scene {sc!r}; valid scene indices: "
                                  f"1-{suite.num_scenes}")


def physics_fingerprint(robot: str = DEFAULT_ROBOT) -> str:
    """Hash of what decides an episode's outcome besides the run's options: MuJoCo's version, the cell
    and robot models (XML bytes), the robot spec's values (gripper geometry included), and the code
    that turns them into episodes by its version: :data:`grare_sim.loop.config.LOOP_VERSION` (the
    loop, its stopping rule, execution, placement, the planners' use and the worker's driver) and
    :data:`grare_sim.sim.scene.SETTLE_VERSION` (how a pile is dropped and settled). The loop's
    parameters are hashed by their values with the rest of the run's configuration (``loop``)."""
    import dataclasses
    import hashlib
    import json

    import mujoco

    from grare_sim.loop.config import LOOP_VERSION
    from grare_sim.paths import ROOT
    from grare_sim.robots import get_robot
    from grare_sim.sim.scene import SETTLE_VERSION

    spec = get_robot(robot)
    h = hashlib.sha1(json.dumps([mujoco.__version__, LOOP_VERSION, SETTLE_VERSION]).encode())
    files = sorted((ROOT / "assets" / "cell").glob("*.xml")) + sorted((ROOT / "assets" / "robots").rglob("*.xml"))
    files += [spec.arm_xml, spec.gripper_xml, spec.cell_xml]  # a registered robot's own models, wherever they are
    for f in dict.fromkeys(Path(f).resolve() for f in files):  # each file once, in the order above
        h.update(f.read_bytes())
    values = {k: v for k, v in dataclasses.asdict(spec).items() if not isinstance(v, Path)}
    h.update(json.dumps(values, sort_keys=True, default=str).encode())
    return h.hexdigest()[:12]
