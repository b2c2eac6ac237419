"""Actions of a vector env checked in this process, before they reach the sub-env workers.

Gymnasium's ``AsyncVectorEnv`` shuts a worker down when its ``step()``
raises, so one bad action (an :class:`~grare_sim.errors.ActionError` inside a
worker) leaves the vector env unusable. :class:`CheckedActions` raises the
same one-line error here, before anything is sent: every sub-env stays as it
was and the next good action steps as usual::

    envs = CheckedActions(gym.make_vec("GraRePick-v0", num_envs=2, vectorization_mode="async"))
"""

from __future__ import annotations

import numpy as np
from gymnasium.vector import VectorWrapper

from grare_sim.errors import ActionError
from grare_sim.gym_env.checks import check_action


class CheckedActions(VectorWrapper):
    """A vector env of ``GraRePick-v0`` copies whose ``step()`` checks every row of the action batch first."""

    def step(self, actions):
        n = int(self.single_action_space.shape[0])
        try:
            batch = np.asarray(actions)
        except Exception as exc:  # ragged nested lists
            raise ActionError(f"actions must be an array of shape ({self.num_envs}, {n}); got an unreadable "
                              f"{type(actions).__name__} ({type(exc).__name__})") from None
        if batch.ndim < 1 or batch.shape[0] != self.num_envs:
            raise ActionError(f"actions must be an array of shape ({self.num_envs}, {n}), one row per sub-env; "
                              f"got shape {batch.shape}")
        for i in range(self.num_envs):
            try:
                check_action(batch[i], n)
            except ActionError as exc:
                raise ActionError(f"sub-env {i}: {exc}") from None
        return self.env.step(actions)
