"""Bench episodes as Ray tasks (``grare-sim bench --backend ray [--address ADDR]``).

:class:`RayPool` offers the two calls of ``multiprocessing.Pool`` the bench
uses, so the driver stays the only writer of the run directory and resumes as
with local workers. Each task builds its cell inside the worker; objects come
from the object cache (``GRARE_SIM_CACHE``, passed on to the workers: point it
at a shared filesystem on a multi-node cluster, or let each node build its own).
"""

from __future__ import annotations

import os

from grare_sim.errors import ConfigError

_INITIALISED = False


def _call(fn, args: tuple):
    global _INITIALISED
    if not _INITIALISED:  # once per Ray worker process, as the local pool's initializer
        from grare_sim.bench.worker import _worker_init

        _worker_init()
        _INITIALISED = True
    return fn(*args)


class RayPool:
    """``apply`` and ``imap_unordered`` on Ray tasks of one CPU each.

    Args:
        address: an existing cluster (``ray://host:10001`` or ``auto``); None
            starts a local Ray instance for this run.
        num_cpus: CPUs of the local instance (ignored with an address).
    """

    def __init__(self, address: str | None = None, num_cpus: int | None = None):
        try:
            import ray
        except ImportError:
            raise ConfigError("--backend ray needs Ray: pip install 'grare-sim[ray]' (or pip install ray)") from None
        self.ray = ray
        self._owns = not ray.is_initialized()
        if self._owns:
            env = {k: os.environ[k] for k in ("GRARE_SIM_CACHE", "MUJOCO_GL") if k in os.environ}
            env.setdefault("OPENBLAS_NUM_THREADS", os.environ.get("OPENBLAS_NUM_THREADS", "1"))  # one CPU per task
            kw = {"address": address} if address else {"num_cpus": num_cpus}
            try:
                ray.init(**kw, include_dashboard=False, log_to_driver=False,
                         runtime_env={"env_vars": env} if env else None)
            except (ConnectionError, ValueError, RuntimeError) as exc:
                raise ConfigError(f"cannot start or reach Ray ({'address ' + address if address else 'local'}): "
                                  f"{' '.join(str(exc).split())[:200]}") from None
        self._task = ray.remote(num_cpus=1, max_retries=0)(_call)

    def apply(self, fn, args: tuple = ()):
        return self.ray.get(self._task.remote(fn, tuple(args)))

    def imap_unordered(self, fn, iterable):
        pending = [self._task.remote(fn, (a,)) for a in iterable]
        while pending:
            done, pending = self.ray.wait(pending, num_returns=1)
            yield self.ray.get(done[0])

    def close(self) -> None:
        if self._owns and self.ray.is_initialized():
            self.ray.shutdown()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
