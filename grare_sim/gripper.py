"""The Robotiq 2F-85's dimensions (:mod:`grare_sim.robots.robotiq_2f85`), under their older name."""

from grare_sim.robots.robotiq_2f85 import *  # noqa: F401,F403
from grare_sim.robots.robotiq_2f85 import EMPTY_GAP, FLANGE_TO_TCP, MAX_WIDTH, PREGRASP_OFFSET  # noqa: F401
