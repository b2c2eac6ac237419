"""The closed loop in parts: records, grasp motion, execution, placement, the episode and PickLoop."""

from grare_sim.loop.episode import Episode
from grare_sim.loop.execution import GraspResult, Hand, grasp_and_lift, transfer_planner
from grare_sim.loop.pick_loop import PickLoop
from grare_sim.loop.records import AttemptRecord, Observation, approach_axis_ok, check_scores

__all__ = ["PickLoop", "Episode", "Observation", "AttemptRecord", "GraspResult", "Hand", "grasp_and_lift",
           "transfer_planner", "approach_axis_ok", "check_scores"]
