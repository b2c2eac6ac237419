"""Scene suites: TOML presets in envs/ that turn (suite, index, seed) into a scene recipe.

A suite file::

    name = "paper10"
    description = "..."
    split = "mixed"            # seen | similar | novel | mixed (similar + novel) | all
    sources = ["ycb", "proc"]  # object sources to draw from
    ycb_fraction = 0.5         # chance that each object is drawn from YCB (when both sources are on)

    [[groups]]
    difficulty = "easy"
    scenes = [1, 2]            # first and last 1-based scene index, inclusive
    count = [3, 4]             # object count range, inclusive
    mode = "packed"            # pile | packed | mixed (either, 50/50)

Every random choice of a scene comes from ``scene_rng(suite, index, seed)``.
"""

from __future__ import annotations

import tomllib
import zlib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from grare_sim.errors import ConfigError, unknown
from grare_sim.paths import SUITES

#: The suite of ``bench`` and the env unless ``--suite`` / ``suite=`` says otherwise (the paper's ten scenes).
DEFAULT_SUITE = "paper10"

SPLIT_CHOICES = ("seen", "similar", "novel", "mixed", "all")
MODE_CHOICES = ("pile", "packed", "mixed")
SOURCE_CHOICES = ("ycb", "proc")
DIFFICULTIES = ("easy", "medium", "hard")


@dataclass(frozen=True)
class Group:
    difficulty: str
    first: int
    last: int
    count: tuple[int, int]
    mode: str


@dataclass(frozen=True)
class Suite:
    name: str
    description: str
    split: str
    sources: tuple[str, ...]
    ycb_fraction: float
    groups: tuple[Group, ...]
    path: Path

    @property
    def num_scenes(self) -> int:
        return max(g.last for g in self.groups)

    def group(self, index: int) -> Group:
        for g in self.groups:
            if g.first <= index <= g.last:
                return g
        raise ConfigError(f"suite {self.name!r} has no scene {index}; valid scene indices: 1-{self.num_scenes}")


@dataclass(frozen=True)
class SceneRecipe:
    """What one scene holds, before any physics."""

    suite: str
    index: int
    seed: int
    difficulty: str
    mode: str
    split: str
    object_ids: tuple[str, ...]
    draw: int = 0  # feasible draws skipped before this one (a packed layout that could not be placed)
    source: str = ""  # the suite file's path when it was drawn from one ("" for a built-in suite by name)


def list_suites() -> list[str]:
    return sorted(p.stem for p in SUITES.glob("*.toml"))


def suite_path(name: str) -> Path:
    return Path(name) if name.endswith(".toml") else SUITES / f"{name}.toml"


def suite_sha(name: str) -> str:
    """First 16 hex digits of the SHA-256 of the suite file's bytes (what a run's scenes come from)."""
    import hashlib

    load_suite(name)  # an unknown suite is one line naming the valid ones
    return hashlib.sha256(suite_path(name).read_bytes()).hexdigest()[:16]


@lru_cache(maxsize=64)
def load_suite(name: str) -> Suite:
    """Load envs/<name>.toml (or a path to a .toml file) and validate it."""
    if not isinstance(name, str) or not name:
        raise unknown("suite", name, list_suites())
    path = suite_path(name)
    if not path.is_file():
        raise unknown("suite", name, list_suites())
    try:
        raw = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"malformed suite file {path}: {' '.join(str(exc).split())[:200]}") from None
    return _parse(raw, path)


def _field(raw: dict, key: str, path: Path, kind=None):
    if key not in raw:
        raise ConfigError(f"suite file {path} lacks the required key {key!r}")
    value = raw[key]
    if kind is not None and not isinstance(value, kind):
        raise ConfigError(f"suite file {path}: {key!r} must be {kind.__name__}, got {value!r}")
    return value


def _choice(value, choices, what: str, path: Path):
    if value not in choices:
        raise ConfigError(f"suite file {path}: unknown {what} {value!r}; valid choices: {', '.join(choices)}")
    return value


SUITE_KEYS = ("name", "description", "split", "sources", "ycb_fraction", "groups")
GROUP_KEYS = ("difficulty", "scenes", "count", "mode")


def _int_pair(g: dict, key: str, path: Path) -> tuple[int, int]:
    v = _field(g, key, path)
    if (not isinstance(v, list) or len(v) != 2
            or not all(isinstance(x, int) and not isinstance(x, bool) for x in v)):
        raise ConfigError(f"suite file {path}: {key!r} must be two integers [first, last], got {v!r}")
    return int(v[0]), int(v[1])


def _no_unknown_keys(raw: dict, valid: tuple, where: str, path: Path) -> None:
    extra = sorted(set(raw) - set(valid))
    if extra:
        raise ConfigError(f"suite file {path}: unknown key {extra[0]!r} in {where}; valid keys: {', '.join(valid)}")


def _parse(raw: dict, path: Path) -> Suite:
    _no_unknown_keys(raw, SUITE_KEYS, "the suite", path)
    split = _choice(_field(raw, "split", path, str), SPLIT_CHOICES, "split", path)
    sources = raw.get("sources", list(SOURCE_CHOICES))
    if not isinstance(sources, list) or not sources:
        raise ConfigError(f"suite file {path}: 'sources' must be a non-empty list of {', '.join(SOURCE_CHOICES)}")
    sources = tuple(sources)
    for s in sources:
        _choice(s, SOURCE_CHOICES, "source", path)
    for key in ("name", "description"):
        if key in raw and not isinstance(raw[key], str):
            raise ConfigError(f"suite file {path}: {key!r} must be a string, got {raw[key]!r}")
    groups = []
    raw_groups = _field(raw, "groups", path, list)
    if not raw_groups:
        raise ConfigError(f"suite file {path}: 'groups' is empty; add at least one [[groups]] table")
    for g in raw_groups:
        if not isinstance(g, dict):
            raise ConfigError(f"suite file {path}: each entry of 'groups' must be a [[groups]] table, got {g!r}")
        _no_unknown_keys(g, GROUP_KEYS, "a [[groups]] table", path)
        first, last = _int_pair(g, "scenes", path)
        lo, hi = _int_pair(g, "count", path)
        if not (1 <= first <= last <= 100_000 and 1 <= lo <= hi <= 40):
            raise ConfigError(f"suite file {path}: bad group ranges scenes={[first, last]} count={[lo, hi]} "
                              f"(need 1 <= first <= last and 1 <= low <= high <= 40)")
        groups.append(Group(
            difficulty=_choice(_field(g, "difficulty", path, str), DIFFICULTIES, "difficulty", path),
            first=first, last=last, count=(lo, hi),
            mode=_choice(_field(g, "mode", path, str), MODE_CHOICES, "mode", path),
        ))
    groups.sort(key=lambda g: g.first)
    expected = 1
    for g in groups:
        if g.first != expected:
            raise ConfigError(f"suite file {path}: scene indices must run 1..N without gaps or overlaps "
                              f"(group at {g.first})")
        expected = g.last + 1
    return Suite(
        name=str(raw.get("name", path.stem)), description=str(raw.get("description", "")),
        split=split, sources=sources, ycb_fraction=_fraction(raw.get("ycb_fraction", 0.5), path),
        groups=tuple(groups), path=path,
    )


def _fraction(value, path: Path) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
        raise ConfigError(f"suite file {path}: ycb_fraction must be a number in [0, 1], got {value!r}")
    return float(value)


PACK_AREA_SHARE = 0.45  # of the bin floor that packed footprints may cover
PACK_DRAWS = 200  # draws tried to fill a packed scene
BIN_FLOOR_AREA = 0.20 * 0.24  # m^2, grasping-bin interior (assets/cell/cell.xml)


def _footprint_area(object_id: str) -> float:
    """Floor area of an object placed packed: upright, or lying on its side when too long to stand."""
    from grare_sim.sim import objects

    x, y, z = objects.get_object(object_id).extents
    if max(x, y) < 0.19:
        return x * y
    e = sorted((x, y, z))
    return e[2] * e[0]  # lying: the longest side along the floor, the thinnest up


def scene_rng(suite: str, index: int, seed: int) -> np.random.Generator:
    """The one generator every random choice of a scene flows from."""
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, int(index), zlib.crc32(suite.encode())])


def object_pool(suite: Suite) -> list[str]:
    """Object ids a suite draws from (split and source filters applied, sorted)."""
    from grare_sim.sim import objects

    splits = {"mixed": ("similar", "novel"), "all": ("seen", "similar", "novel")}.get(suite.split, (suite.split,))
    pool = []
    for s in splits:
        pool += [o for o in objects.list_objects(s) if o.split("/")[0] in suite.sources]
    return sorted(set(pool))


def _draw_objects(suite: Suite, pool: list, count: int, mode: str, rng: np.random.Generator):
    """``count`` distinct objects; for packed scenes within the floor-area budget (None if not found)."""
    from grare_sim.sim import objects

    # Draw each object's source first, so the few YCB objects are not swamped by procedural ones.
    by_source = {src: [o for o in pool if o.split("/")[0] == src] for src in suite.sources}
    both = bool(by_source.get("ycb")) and bool(by_source.get("proc"))
    p_ycb = suite.ycb_fraction if both else float(bool(by_source.get("ycb")))
    chosen: list[str] = []
    area = 0.0
    for _ in range(PACK_DRAWS):
        if len(chosen) == count:
            break
        src = "ycb" if rng.random() < p_ycb else "proc"
        left = [o for o in by_source[src] if o not in chosen] or [o for o in pool if o not in chosen]
        obj = left[int(rng.integers(len(left)))]
        if not objects.top_down_graspable(obj):
            continue  # e.g. a 60 x 110 x 120 mm box lying flat: wider than the jaws from above
        if mode == "packed":
            fp = _footprint_area(obj)
            if area + fp > PACK_AREA_SHARE * BIN_FLOOR_AREA:
                continue
            area += fp
        chosen.append(obj)
    return chosen if len(chosen) == count else None


REDRAWS = 32  # further draws from the same stream before a group is declared impossible


def recipe(suite_name: str, index: int, seed: int = 0, *, skip: int = 0) -> SceneRecipe:
    """Draw the scene recipe for (suite, 1-based index, seed).

    A draw that cannot be packed is followed by the next draw of the same
    generator, so every (suite, index, seed) gives a scene. ``skip`` passes
    over that many feasible draws; the scene builder uses it when the objects
    of a draw fit by area but no side-by-side layout places them.
    """
    suite = load_suite(suite_name)
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 1 <= index <= suite.num_scenes:
        raise ConfigError(f"suite {suite.name!r} has no scene {index!r}; valid scene indices: 1-{suite.num_scenes}")
    group = suite.group(int(index))
    rng = scene_rng(suite.name, int(index), seed)
    count = int(rng.integers(group.count[0], group.count[1] + 1))
    mode = group.mode if group.mode != "mixed" else ("pile" if rng.random() < 0.5 else "packed")
    pool = object_pool(suite)
    if count > len(pool):
        raise ConfigError(f"suite {suite.name!r} asks for {count} objects but its pool holds {len(pool)}")
    chosen = _draw_objects(suite, pool, count, mode, rng)
    if chosen is None and group.mode == "mixed":
        mode = "pile"  # a mixed group falls back to a pile when the draw cannot lie side by side
        chosen = _draw_objects(suite, pool, count, mode, rng)
    found = 0 if chosen is not None else -1
    for _ in range(REDRAWS + skip):
        if found == skip:
            break
        chosen = _draw_objects(suite, pool, count, mode, rng)
        found += chosen is not None
    if found != skip:
        raise ConfigError(f"suite {suite.name!r} scene {index}: {count} objects never fit side by side in the "
                          f"grasping bin ({mode} mode, {REDRAWS} draws); use mode 'pile' or fewer objects")
    return SceneRecipe(
        suite=suite.name, index=int(index), seed=int(seed), difficulty=group.difficulty, mode=mode,
        split=suite.split, object_ids=tuple(chosen), draw=int(skip),
        source=suite_name if suite_name != suite.name else "",
    )


