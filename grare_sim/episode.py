"""The closed loop's names under their older home; the loop lives in :mod:`grare_sim.loop`."""

from grare_sim.loop.episode import Episode  # noqa: F401
from grare_sim.loop.execution import (APPROACH_FORCE_LIMIT, GUARD_FORCE, GUARD_SLACK, PRESHAPE_MARGIN,  # noqa: F401
                                      TRANSFER_CHECK_BUDGET, TRANSFER_PLANNER, TRANSFER_SEEDS, GraspResult, Hand,
                                      grasp_and_lift, transfer_planner)
from grare_sim.loop.grasp_motion import APPROACH_CLEARANCE, APPROACH_STEPS, LIFT_HEIGHT  # noqa: F401
from grare_sim.loop.pick_loop import MAX_IK_TRIES, MAX_PLAN_TRIES, MIN_OBJECT_PIXELS, PickLoop  # noqa: F401
from grare_sim.loop.placement import (MIN_PLACE_HEIGHT, PLACE_GRID, PLACE_HEIGHT, PLACE_SPOTS,  # noqa: F401
                                      PLACE_WALL_MARGIN, PLACE_YAWS, RELEASE_CLEARANCE)
from grare_sim.loop.placement import inside_xy as _inside_xy  # noqa: F401
from grare_sim.loop.records import (FAILURES, SCORE_QUANTILES, AttemptRecord, Observation,  # noqa: F401
                                    approach_axis_ok, check_scores)
from grare_sim.protocol import EMPTY_OBSERVATIONS_TO_STOP, MAX_CYCLES  # noqa: F401
from grare_sim.robots.robotiq_2f85 import EMPTY_GAP  # noqa: F401
