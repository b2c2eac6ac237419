"""The paper's closed-loop protocol constants: one source for the loop, the bench and the env."""

#: Paper (real-robot protocol): an episode ends after at most 30 grasp attempts.
MAX_CYCLES = 30
#: Paper: an episode ends after two consecutive observations with no object in the bin.
EMPTY_OBSERVATIONS_TO_STOP = 2
