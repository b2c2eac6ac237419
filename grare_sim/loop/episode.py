"""One episode's accounting: the cycle count, the paper's stopping rule, the records and the summary.

Both drivers of the loop (``grare-sim bench`` and the Gymnasium env) read the episode's state
and summary from here; nothing else counts cycles or decides when an episode ends.
"""

from __future__ import annotations

from grare_sim.errors import OrderError
from grare_sim.loop.config import DEFAULT_LOOP, LoopConfig

#: Paper (real-robot protocol): an episode ends after at most 30 grasp attempts.
MAX_CYCLES = 30
#: The bench's protocols: the paper's (each order its own episodes) and the paired-state one
#: (every order decides from the same saved state each cycle); records name the one that wrote them.
EPISODES, PAIRED = "episodes", "paired-state"
PROTOCOLS = (EPISODES, PAIRED)
#: How a paired-state episode goes on after a cycle (recorded with the run).
BRANCH_RULE = "seeded uniform draw over the orders, each cycle"


class Episode:
    """Stopping rule and bookkeeping of one episode.

    An episode ends after ``max_cycles`` cycles ('max cycles'), after ``config.empty_observations_to_stop``
    consecutive observations with nothing seen in the bin ('bin empty'), when objects are seen
    but no candidate could be executed ('no candidate remains'), or when :meth:`stop` is called
    (e.g. 'physics instability').
    """

    def __init__(self, max_cycles: int = MAX_CYCLES, config: LoopConfig = DEFAULT_LOOP):
        self.max_cycles = int(max_cycles)
        self.empty_to_stop = config.empty_observations_to_stop
        self.cycle = 0
        self.empty_streak = 0
        self.done = False
        self.end_reason = ""
        self.records: list = []  # AttemptRecord of every cycle, in order
        self.pushed: set = set()  # objects some cycle pushed out of the grasping bin unpicked

    def check_open(self) -> None:
        if self.done:
            raise OrderError(f"the episode has ended ({self.end_reason}); start a new one")

    def start_cycle(self, objects_seen: bool) -> int:
        """Count a cycle whose observation did (or did not) see objects in the bin; its number."""
        self.check_open()
        self.cycle += 1
        self.empty_streak = 0 if objects_seen else self.empty_streak + 1
        return self.cycle

    def stop(self, reason: str) -> None:
        self.done, self.end_reason = True, reason

    def end_cycle(self, rec, before: set, after: set, placed: set) -> None:
        """Record ``rec`` (objects in the grasping bin ``before`` and ``after`` the cycle, objects now
        in the placement bin ``placed``) and apply the stopping rule."""
        rec.pushed_out = sorted(o for o in before - after if o not in placed and o != rec.object)
        self.records.append(rec)
        self.pushed |= set(rec.pushed_out)
        if self.done:
            return
        if self.cycle >= self.max_cycles:
            self.stop("max cycles")
        elif self.empty_streak >= self.empty_to_stop:
            self.stop("bin empty")
        elif rec.executed_slot < 0 and self.empty_streak == 0:
            # objects are still seen but no candidate could be executed
            self.stop("no candidate remains")

    def summary(self, in_place_bin, left) -> dict:
        """The episode's outcome given the objects now in the placement bin and those ``left`` in the
        grasping bin: placed counts every object a successful attempt delivered (a later release may
        knock it over the placement bin's wall; it still reached the bin) and any other object now
        in that bin."""
        attempts = [r.to_dict() for r in self.records]
        delivered = {a["object"] for a in attempts if a["outcome"] == "success"}
        placed = sorted(delivered | set(in_place_bin))
        left = list(left)
        return {"objects_placed": len(placed), "objects_left": len(left),
                "pushed_out": sorted(o for o in self.pushed if o not in placed and o not in left),
                "end_reason": self.end_reason, "cycles": self.cycle, "attempts": attempts}
