"""The loop's parameters in one frozen object: :class:`LoopConfig`.

Every number the closed loop uses to pick, grasp, lift, transfer and release lives here once, with
its source. A bench run records the values it ran with (``config.json``, key ``loop``) and hashes
them with the rest of its configuration; ``grare-sim bench --loop KEY=VALUE`` and
``--loop-config FILE.toml`` override them. The code that turns these values into motion (the
stopping rule, execution, placement, the worker's episode driver) is versioned by
:data:`LOOP_VERSION`, which enters the run's physics fingerprint.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, fields
from pathlib import Path

from grare_sim.errors import ConfigError
from grare_sim.perception import MIN_OBJECT_PIXELS
from grare_sim.planning.executor import CLOSE_SPEED

#: Version of the loop's code at equal :class:`LoopConfig` values. Bump it with any change that
#: moves an episode's records; the golden reference (``grare-sim doctor``) records it, and
#: writing a new reference whose loop layer moved at an unchanged version is refused.
LOOP_VERSION = 1


@dataclass(frozen=True, kw_only=True)
class LoopConfig:
    """The closed loop's parameters (SI units; angles in rad)."""

    # --- the episode ---------------------------------------------------------------------------------
    #: Paper: an episode ends after two consecutive observations with no object in the bin.
    empty_observations_to_stop: int = 2
    #: An object counts as seen in the bin from this many pixels of its segment.
    min_object_pixels: int = MIN_OBJECT_PIXELS
    # --- choosing the grasp --------------------------------------------------------------------------
    max_ik_tries: int = 40  # candidates examined per cycle
    max_plan_tries: int = 6  # candidates sent to the planner per cycle
    plan_time: float = 0.25  # s of OMPL planning time per query (the check budget bounds it too)
    # --- approach, grasp and lift ------------------------------------------------------------------------
    approach_steps: int = 6  # IK points along the straight approach
    lift_steps: int = 4  # IK points along the lift
    lift_height: float = 0.15  # m, straight up after closing
    max_joint_jump: float = 0.5  # rad between neighbouring IK points: more is a branch switch
    approach_clearance: float = 0.003  # m: wrist, palm and camera keep this far from the cell
    guard_force: float = 5.0  # N against the cell halts the straight approach (a guarded move)
    approach_force_limit: float = 20.0  # N against the cell during the approach counts as a collision
    close_speed: float = CLOSE_SPEED  # m/s of total finger travel while closing (the executor's default)
    speed_scale: float = 0.6  # share of the arm's joint velocity and acceleration limits used
    # --- transfer and the way back -------------------------------------------------------------------
    # RRTConnect's first solution, then shortcutting; the paper's RRT* stays for the grasp motion.
    transfer_planner: str = "rrtconnect"  # OMPL planner of the transfer with the held object and the way back
    transfer_seeds: tuple = (0, 1)  # planner seeds tried in turn per transfer query
    transfer_check_budget: int = 20000  # validity checks per transfer query
    # --- release ---------------------------------------------------------------------------------
    place_height: float = 0.22  # m, highest TCP height above the placement-bin floor at release
    min_place_height: float = 0.06  # m, lowest release height (the fingers clear the bin floor)
    release_clearance: float = 0.02  # m between the held object's lowest point and the bin floor
    place_wall_margin: float = 0.005  # m a released footprint keeps inside the placement bin's walls
    pre_place_clearance: float = 0.03  # m between the held object and the bin's rim before the descent
    descent_steps: int = 4  # IK points along the descent into the placement bin
    max_descent_jump: float = 0.5  # rad between neighbouring IK points of the descent

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "transfer_seeds":
                ok = (isinstance(v, tuple) and len(v) > 0
                      and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in v))
                if not ok:
                    raise ConfigError(f"loop {f.name} must be a non-empty list of seeds (integers >= 0), got {v!r}")
            elif f.type == "int":
                if isinstance(v, bool) or not isinstance(v, int) or v < (0 if f.name == "min_object_pixels" else 1):
                    raise ConfigError(f"loop {f.name} must be a positive integer, got {v!r}")
            elif f.type == "float":
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                    raise ConfigError(f"loop {f.name} must be a finite number >= 0, got {v!r}")
                object.__setattr__(self, f.name, float(v))
        from grare_sim.planning.motion import PLANNERS

        if self.transfer_planner not in PLANNERS:
            raise ConfigError(f"loop transfer_planner {self.transfer_planner!r} is unknown; valid choices: "
                              f"{', '.join(PLANNERS)}")
        if self.min_place_height > self.place_height:
            raise ConfigError(f"loop min_place_height ({self.min_place_height}) is above place_height "
                              f"({self.place_height})")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["transfer_seeds"] = list(self.transfer_seeds)
        return d

    def digest(self) -> str:
        """Hash of the values (what a run's fingerprint takes from the loop's parameters)."""
        return hashlib.sha1(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:12]

    @classmethod
    def from_dict(cls, d: dict, source: str = "loop") -> LoopConfig:
        """A config from ``d`` (missing keys keep their defaults); an unknown key is one line naming
        the valid ones."""
        if not isinstance(d, dict):
            raise ConfigError(f"{source}: expected a table of loop parameters, got {type(d).__name__}")
        names = [f.name for f in fields(cls)]
        for k in d:
            if k not in names:
                raise ConfigError(f"{source}: unknown loop parameter {k!r}; valid choices: {', '.join(names)}")
        vals = dict(d)
        if isinstance(vals.get("transfer_seeds"), list):
            vals["transfer_seeds"] = tuple(vals["transfer_seeds"])
        return cls(**vals)

    @classmethod
    def from_toml(cls, path: str | Path) -> LoopConfig:
        """A config from a TOML file of ``key = value`` lines (or a ``[loop]`` table)."""
        import tomllib

        p = Path(path)
        try:
            d = tomllib.loads(p.read_text())
        except FileNotFoundError:
            raise ConfigError(f"--loop-config {p}: no such file") from None
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
            raise ConfigError(f"--loop-config {p}: not a readable TOML file ({e})") from None
        return cls.from_dict(d.get("loop", d) if set(d) <= {"loop"} else d, source=str(p))

    def override(self, items: list[str]) -> LoopConfig:
        """This config with ``KEY=VALUE`` items applied (values parsed as the field's type)."""
        vals = self.to_dict()
        for item in items:
            key, sep, text = item.partition("=")
            key = key.strip().replace("-", "_")
            if not sep:
                raise ConfigError(f"--loop {item!r}: expected KEY=VALUE, e.g. max_ik_tries=20")
            vals[key] = _parse(key, text.strip())
        return LoopConfig.from_dict(vals, source="--loop")


def _parse(key: str, text: str):
    """A ``--loop`` value as its field's type (an unknown key is left to :meth:`LoopConfig.from_dict`)."""
    kinds = {f.name: f.type for f in fields(LoopConfig)}
    kind = kinds.get(key)
    try:
        if kind == "int":
            return int(text)
        if kind == "float":
            return float(text)
        if key == "transfer_seeds":
            return tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        what = {"int": "an integer", "float": "a number"}.get(str(kind), "comma-separated integers")
        raise ConfigError(f"--loop {key}={text!r}: expected {what}") from None
    return text


#: The defaults (what the paper's protocol runs with).
DEFAULT_LOOP = LoopConfig()
