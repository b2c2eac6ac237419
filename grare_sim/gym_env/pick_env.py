"""``GraRePick-v0``: the paper's bin-clearing loop as a Gymnasium environment."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from grare_sim.detectors.common import DEFAULT_DETECTOR, DEFAULT_MAX_CANDIDATES
from grare_sim.errors import ConfigError, EnvStateError
from grare_sim.gym_env.checks import SEED_MAX, check_action, flag, whole
from grare_sim.planning.motion import DEFAULT_PLANNER
from grare_sim.sim import forksafe  # noqa: F401  (fork hooks: vector envs fork their workers)
from grare_sim.sim.suites import DEFAULT_SUITE

if TYPE_CHECKING:
    from grare_sim.loop.pick_loop import PickLoop
    from grare_sim.loop.records import Observation

IMAGE_SHAPE = (480, 640)


class WallTimes(Mapping):
    """Wall-clock timings [s] of a cycle, read like a dict.

    Two WallTimes compare equal when they time the same stages: the seconds a
    machine takes are measurements, not part of the environment's state, so
    seeded runs stay equal (``gymnasium``'s ``check_env`` compares infos).
    """

    def __init__(self, seconds: dict):
        self._s = dict(seconds)

    def __getitem__(self, key):
        return self._s[key]

    def __iter__(self):
        return iter(self._s)

    def __len__(self):
        return len(self._s)

    def __eq__(self, other):
        return isinstance(other, WallTimes) and self._s.keys() == other._s.keys()

    __hash__ = None  # type: ignore[assignment]  # unhashable, as Python's data model spells it

    def __repr__(self):
        return f"WallTimes({self._s!r})"


class GraRePickEnv(gym.Env):
    """Clear a cluttered bin with a UR3 + Robotiq 2F-85, one grasp per step.

    Description:
        Each episode is one scene of a suite (``envs/<suite>.toml``) settled in
        MuJoCo. At every step the wrist camera observes the grasping bin from
        the observation pose, a frozen detector proposes grasp candidates, and
        the action orders them. The robot then filters them against the
        observed cloud, and tries them in that order: mink IK, OMPL planning,
        a straight approach, closing until the jaws stall, lift, transfer to
        the placement bin and release, all in physics.

    Observation:
        rgb (480, 640, 3) uint8; depth (480, 640) float32 [m];
        rotations (N, 3, 3), translations (N, 3) [m] (camera frame, GraspNet
        grasp convention), widths (N,) [m], depths (N,) [m], confidences (N,),
        detector_rank (N,) int64, valid (N,) int8 mask; N = ``max_candidates``
        (rows beyond the detector's set are zero and invalid).

    Action:
        Box(-1, 1, (N,)): one score per candidate slot; candidates are tried in
        descending score (ties in slot order; invalid slots are ignored). Any
        integer or float dtype is taken (compared as float64). An action of
        another shape (a longer one included), a bool / complex / object /
        string dtype, NaN or inf, or a value outside [-1, 1] raises
        :class:`~grare_sim.errors.ActionError` before anything changes: the
        cycle is not used up and the observation stays the same. ``step()``
        before ``reset()`` or after the episode ended raises
        :class:`~grare_sim.errors.EnvStateError`.

    Reward:
        1 for an object transferred into the placement bin, else 0.

    Episode End:
        terminated when the grasping bin was seen empty in two consecutive
        observations (the paper's rule), when no candidate can be executed,
        or on a physics blow-up; truncated after max_episode_steps cycles (30, the paper's, by default).

    Robot:
        ``robot=`` names a registered :class:`~grare_sim.robots.RobotSpec` (default: the
        paper's UR3 + 2F-85, ``ur3_2f85``); the scene is built in its cell.
        ``loop_config=`` (a :class:`~grare_sim.loop.config.LoopConfig` or a dict of
        its parameters) sets the loop's parameters; default: the bench's.

    Vector envs:
        ``gym.make_vec("GraRePick-v0", num_envs=N, vectorization_mode="async")``
        works with the default fork context, also after envs rendered in the
        parent (:mod:`grare_sim.sim.forksafe`). Gymnasium shuts a worker down
        when its step raises; :class:`grare_sim.gym_env.vector.CheckedActions`
        checks actions in the parent so a bad one leaves the vector env usable.

    Argument checks:
        Taken as given, never rounded or read as truthy: ``max_candidates``,
        ``scene_index`` and ``scene_seed`` (0 to 2**31 - 1, as bench's seeds)
        are integers, ``depth_noise`` and ``privileged_labels`` bools; anything
        else is one :class:`~grare_sim.errors.ConfigError` line, as are
        ``reset()`` options other than ``scene_index`` and ``scene_seed``. A
        suite file (``suite="mine.toml"``) is read by its path, whatever
        ``name`` it declares.

    Info:
        ``attempt`` (the last :class:`AttemptRecord` as a dict), ``scene``,
        ``cycle`` and ``end_reason``. ``scene`` names the scene: suite, index,
        seed, difficulty and the object ids its recipe draws (what
        ``grare_sim.sim.suites.recipe(suite, index, seed)`` gives anyone, so
        not hidden). Ground truth only when asked for with
        ``privileged_labels=True`` (for the oracle order, training and
        scoring; off by default, so a policy sees only the observation):
        ``privileged_labels``, the ground-truth labels of the current
        candidates, and ``remaining``, the objects still in the grasping bin.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(self, detector: str = DEFAULT_DETECTOR, suite: str = DEFAULT_SUITE, scene_index: int | None = None,
                 scene_seed: int | None = None, planner: str = DEFAULT_PLANNER,
                 max_candidates: int = DEFAULT_MAX_CANDIDATES,
                 depth_noise: bool = True, detector_kwargs: dict | None = None, render_mode: str | None = None,
                 privileged_labels: bool = False, robot: str | None = None, loop_config=None):
        from grare_sim.detectors.base import for_robot, make_detector
        from grare_sim.planning.motion import PLANNERS
        from grare_sim.sim.suites import load_suite

        if not isinstance(planner, str) or planner not in PLANNERS:
            from grare_sim.errors import unknown

            raise unknown("planner", planner, PLANNERS)
        if render_mode not in (None, "rgb_array"):
            raise ConfigError(f"unknown render_mode {render_mode!r}; valid choices: rgb_array, None")
        max_candidates = whole("max_candidates", max_candidates, 1, 1024)
        depth_noise = flag("depth_noise", depth_noise)
        privileged_labels = flag("privileged_labels", privileged_labels)
        if detector_kwargs is not None and not isinstance(detector_kwargs, Mapping):
            raise ConfigError(f"detector_kwargs must be a dict of the detector's options or None, "
                              f"got {detector_kwargs!r}")
        if robot is not None and not isinstance(robot, str):
            raise ConfigError(f"robot must be a registered robot's name or None, got {robot!r}")
        from grare_sim.robots import get_robot

        self.robot = get_robot(robot)  # an unknown robot is one line naming the registered ones
        from grare_sim.loop.config import DEFAULT_LOOP, LoopConfig

        if isinstance(loop_config, Mapping):
            loop_config = LoopConfig.from_dict(dict(loop_config), source="loop_config")
        if loop_config is not None and not isinstance(loop_config, LoopConfig):
            raise ConfigError(f"loop_config must be a LoopConfig, a dict of its parameters or None, "
                              f"got {loop_config!r}")
        self.loop_config = loop_config or DEFAULT_LOOP
        self.suite = load_suite(suite)
        self._suite_arg = suite  # a suite file is read again by its path, never looked up by its name
        if scene_index is not None:
            scene_index = whole("scene_index", scene_index, 1, self.suite.num_scenes,
                                f" (the scenes of suite {self.suite.name!r})")
        if scene_seed is not None:
            scene_seed = whole("scene_seed", scene_seed, 0, SEED_MAX)
        self.detector_name = detector
        self.detector = make_detector(detector, **for_robot(detector, dict(detector_kwargs or {}), self.robot))
        self.scene_index, self.scene_seed = scene_index, scene_seed
        self.planner, self.depth_noise = planner, depth_noise
        self.render_mode = render_mode
        self.privileged = bool(privileged_labels)  # labels and remaining objects in info (ground truth)
        self.n = int(max_candidates)
        n = self.n
        h, w = IMAGE_SHAPE
        self.observation_space = spaces.Dict({
            "rgb": spaces.Box(0, 255, (h, w, 3), np.uint8),
            "depth": spaces.Box(0.0, 10.0, (h, w), np.float32),
            "rotations": spaces.Box(-1.0, 1.0, (n, 3, 3), np.float64),
            "translations": spaces.Box(-5.0, 5.0, (n, 3), np.float64),
            "widths": spaces.Box(0.0, 0.1, (n,), np.float64),
            "depths": spaces.Box(-0.1, 0.1, (n,), np.float64),
            "confidences": spaces.Box(-np.inf, np.inf, (n,), np.float64),
            "detector_rank": spaces.Box(0, 1024, (n,), np.int64),
            "valid": spaces.MultiBinary(n),
        })
        self.action_space = spaces.Box(-1.0, 1.0, (n,), np.float32)
        self.loop: PickLoop | None = None
        self.obs_internal: Observation | None = None
        self._scene_cache: dict = {}
        self._stale: str | None = "step() called before reset()"  # why step() cannot run now; None when it can

    # --- gym API ----------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        from grare_sim.loop.pick_loop import PickLoop
        from grare_sim.sim.scene import build_scene
        from grare_sim.sim.suites import recipe

        self._stale = "step() called after a reset() that failed"  # until this one succeeds
        options = self._check_options(options)
        index = options.get("scene_index", self.scene_index)
        if index is None:
            index = int(self.np_random.integers(1, self.suite.num_scenes + 1))
        scene_seed = options.get("scene_seed", self.scene_seed)
        if scene_seed is None:
            scene_seed = int(self.np_random.integers(0, 2**31 - 1))
        loop_seed = int(self.np_random.integers(0, 2**31 - 1))
        key = (int(index), int(scene_seed))
        if key not in self._scene_cache:
            self._scene_cache = {key: build_scene(recipe(self._suite_arg, int(index), int(scene_seed)),
                                                  robot=self.robot)}
        if self.loop is not None:
            self.loop.close()
        self.loop = PickLoop(self._scene_cache[key], self.detector, planner=self.planner, seed=loop_seed,
                             depth_noise=self.depth_noise, label=self.privileged, max_cycles=self._max_cycles(),
                             config=self.loop_config)
        self.obs_internal = self._observe()
        self._stale = None
        return self._obs(), self._info(None)

    def _check_options(self, options) -> dict:
        """reset()'s options, checked: the same kinds and ranges as the constructor's arguments."""
        if options is None:
            return {}
        if not isinstance(options, Mapping):
            raise ConfigError(f"reset options must be a dict (scene_index, scene_seed) or None, got {options!r}")
        extra = sorted(map(str, set(options) - {"scene_index", "scene_seed"}))
        if extra:
            raise ConfigError(f"unknown reset option {extra[0]!r}; valid choices: scene_index, scene_seed")
        out = {}
        if options.get("scene_index") is not None:
            out["scene_index"] = whole("scene_index", options["scene_index"], 1, self.suite.num_scenes,
                                       f" (the scenes of suite {self.suite.name!r})")
        if options.get("scene_seed") is not None:
            out["scene_seed"] = whole("scene_seed", options["scene_seed"], 0, SEED_MAX)
        return out

    def _max_cycles(self) -> int:
        """The loop's own cycle limit.

        Built by ``gym.make``, the episode length is the TimeLimit's (``max_episode_steps``,
        registered as the paper's 30), so the loop must not stop first; built directly,
        the paper's 30 cycles.
        """
        from grare_sim.loop.episode import MAX_CYCLES

        return MAX_CYCLES if self.spec is None else 2**31 - 1

    def step(self, action):
        if self._stale:
            raise EnvStateError(f"{self._stale}; call reset() first")
        episode = self.loop.episode  # the stopping rule and the records, as the bench's
        if episode.done:
            raise EnvStateError(f"step() called after the episode ended ({episode.end_reason}); call reset()")
        obs = self.obs_internal
        scores = self._check_action(action)[: len(obs.candidates)]
        try:
            rec = self.loop.attempt(obs, scores, order_seconds=self.order_seconds)
            if not episode.done:
                self.obs_internal = self._observe()
        except Exception as exc:  # e.g. a DetectorError: the loop moved on, its observation did not
            self._stale = f"step() called after a step() that failed ({type(exc).__name__})"
            raise
        reward = 1.0 if rec.outcome == "success" else 0.0
        terminated = episode.done and episode.end_reason != "max cycles"
        truncated = episode.done and episode.end_reason == "max cycles"
        return self._obs(), reward, terminated, truncated, self._info(rec)

    def summary(self) -> dict:
        """The current episode's outcome as ``grare-sim bench`` records it (objects placed and left,
        pushed out, end reason, cycles, every attempt): ground truth, for scoring."""
        if self.loop is None:
            raise EnvStateError("summary() called before reset() or after close()")
        return self.loop.summary()

    def render(self):
        if self.render_mode == "rgb_array" and self.obs_internal is not None:
            return self.obs_internal.frame.rgb.copy()
        return None

    def close(self):
        if self.loop is not None:
            self.loop.close()
            self.loop = None
        self._stale = "step() called after close()"

    # --- helpers ------------------------------------------------------------
    def _check_action(self, action) -> np.ndarray:
        """The action as float64 scores, or ActionError before any state changes."""
        return check_action(action, self.n)

    def _observe(self):
        """Observe, keeping the detector's first ``max_candidates`` rows (labels alike)."""
        obs = self.loop.observe()
        c = obs.candidates
        if len(c) > self.n:
            obs.keep(np.sort(c.detector_order()[: self.n]))
        self.order_seconds = 0.0
        return obs

    def set_order_time(self, seconds: float) -> None:
        """Record how long the caller's ordering policy took (reported as latency)."""
        self.order_seconds = float(seconds)

    @property
    def frame(self):
        """The current RGBDFrame (policies such as GraRe need intrinsics and pose)."""
        return self.obs_internal.frame

    @property
    def candidates(self):
        """The current candidates, row i = observation slot i."""
        return self.obs_internal.candidates

    @property
    def labels(self):
        """Privileged ground-truth labels of the current candidates (None unless ``privileged_labels=True``)."""
        return self.obs_internal.labels

    def _obs(self) -> dict:
        o = self.obs_internal
        assert o is not None  # called after reset() or step() observed
        c = self.candidates
        n, k = self.n, len(c)
        out = {
            "rgb": o.frame.rgb,
            "depth": o.frame.depth,
            "rotations": np.zeros((n, 3, 3)),
            "translations": np.zeros((n, 3)),
            "widths": np.zeros(n),
            "depths": np.zeros(n),
            "confidences": np.zeros(n),
            "detector_rank": np.zeros(n, dtype=np.int64),
            "valid": np.zeros(n, dtype=np.int8),
        }
        out["rotations"][:k] = c.rotations
        out["translations"][:k] = np.clip(c.translations, -5, 5)
        out["widths"][:k] = np.clip(c.widths, 0, 0.1)
        out["depths"][:k] = np.clip(c.depths, -0.1, 0.1)
        out["confidences"][:k] = c.scores
        out["detector_rank"][:k] = c.detector_rank
        out["valid"][:k] = 1
        return out

    def _info(self, rec) -> dict:
        loop = self.loop
        assert loop is not None  # called after reset() or step(), which need the loop
        info = {
            "scene": {"suite": self.suite.name, "index": loop.scene.recipe.index, "seed": loop.scene.recipe.seed,
                      "difficulty": loop.scene.recipe.difficulty, "objects": list(loop.scene.recipe.object_ids)},
            "cycle": loop.cycle,
            "end_reason": loop.end_reason,
        }
        if rec is not None:
            info["attempt"] = rec.to_dict()
            info["attempt"]["timings"] = WallTimes(info["attempt"]["timings"])
        if self.privileged:
            info["remaining"] = loop.remaining()
        lab = self.obs_internal.labels if self.obs_internal is not None else None
        if self.privileged and lab is not None:
            k = min(len(lab.mu), self.n)
            info["privileged_labels"] = {"mu": lab.mu[:k], "collision": lab.collision[:k], "empty": lab.empty[:k],
                                         "object_id": lab.object_id[:k]}
        return info
