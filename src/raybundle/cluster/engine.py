"""A Dask engine for the image stages: a ``dask.distributed`` client on an existing cluster or on a LocalCluster.

The feature stages take an optional ``engine``: feature extraction submits one task per image, matching one task
per pair (match and verify), and the results come back as they finish. Without an engine they use the in-process
pool as before. What moves between the client and the workers:

- images: their bytes, read by the client (no shared filesystem is assumed), unless ``shared_workspace``, where the
  workers read the image paths and write the feature files into the workspace themselves;
- features: the arrays, back to the client, which writes the workspace's feature cache;
- descriptors for matching: each image's prepared descriptors scattered once (``scatter``), then referenced by
  every pair task that needs them (Dask moves them to the worker that runs the task and keeps them there);
- verified pairs: the inlier matches and two-view geometry of each pair, small arrays.

``dask`` is the ``[cluster]`` extra; it is imported when an engine is opened, not before.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from concurrent.futures import Executor, Future
from dataclasses import dataclass

__all__ = ["ClusterOptions", "DaskEngine", "open_engine"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ClusterOptions:
    """Where the image stages run.

    scheduler: address of a running ``dask scheduler`` (e.g. "tcp://10.0.0.5:8786"), or None. workers: with no
    scheduler, start a LocalCluster of this many single-threaded worker processes (None: no cluster, the
    in-process pool). shared_workspace: the workers see the client's files under the same paths (an NFS share, one
    machine): images are read and feature files written by the workers instead of moved as bytes (False).
    """

    scheduler: str | None = None
    workers: int | None = None
    shared_workspace: bool = False

    def check(self) -> None:
        """Raise ValueError naming the first bad option."""
        if self.scheduler is not None and self.workers is not None:
            raise ValueError("give a scheduler address or a number of workers, not both")
        if self.scheduler is not None and (not isinstance(self.scheduler, str) or "://" not in self.scheduler):
            raise ValueError(f"scheduler must be an address such as tcp://HOST:PORT, got {self.scheduler!r}")
        w = self.workers
        if w is not None and not (isinstance(w, int) and not isinstance(w, bool) and w >= 1):
            raise ValueError(f"workers must be a positive integer, got {w!r}")

    @property
    def enabled(self) -> bool:
        return self.scheduler is not None or self.workers is not None


class DaskEngine:
    """A connected ``distributed.Client`` (and the LocalCluster it started, if any).

    ``submit(fn, *args)`` returns a ``concurrent.futures.Future``; arguments may be handles from ``scatter``.
    ``run_on_workers(fn)`` runs a set-up function once on every worker (and on workers that join later).
    """

    def __init__(self, client, cluster=None, shared_workspace: bool = False) -> None:
        self.client = client
        self.cluster = cluster
        self.shared_workspace = shared_workspace
        self._executor: Executor = client.get_executor(pure=False)

    @property
    def num_workers(self) -> int:
        return len(self.client.scheduler_info().get("workers", {}))

    def submit(self, fn: Callable, *args) -> Future:
        return self._executor.submit(fn, *args)

    def scatter(self, data):
        """Put ``data`` on the cluster once; the handle stands for it in ``submit`` arguments."""
        return self.client.scatter([data], hash=False)[0]  # a list: a tuple would be scattered item by item

    def run_on_workers(self, fn: Callable) -> None:
        """Run ``fn()`` on every worker now, and on every worker that joins later (a worker plugin)."""
        from distributed.diagnostics.plugin import WorkerPlugin

        class _Setup(WorkerPlugin):
            name = f"raybundle-setup-{fn.__module__}.{fn.__qualname__}"

            def setup(self, worker) -> None:
                fn()

        self.client.register_plugin(_Setup(), name=_Setup.name)

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    def __enter__(self) -> DaskEngine:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_engine(options: ClusterOptions, timeout: float = 60.0) -> DaskEngine | None:
    """A ``DaskEngine`` for the options (None when they ask for none). Raises ValueError for bad options and
    OSError when the scheduler cannot be reached within ``timeout`` seconds."""
    options.check()
    if not options.enabled:
        return None
    from distributed import Client, LocalCluster

    if options.scheduler is not None:
        try:
            client = Client(options.scheduler, timeout=timeout)
        except (OSError, TimeoutError) as exc:
            raise OSError(f"cannot reach the Dask scheduler at {options.scheduler} ({exc})") from None
        log.info("Dask: connected to %s (%d workers)", options.scheduler,
                 len(client.scheduler_info().get("workers", {})))
        return DaskEngine(client, None, options.shared_workspace)
    # One thread per worker process: numpy, OpenCV and numba release the GIL but each task keeps a core busy.
    cluster = LocalCluster(n_workers=options.workers, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(cluster, timeout=timeout)
    # Its workers could read this machine's files, but data moves as for a remote cluster unless asked: the same
    # code path, tested on one machine.
    return DaskEngine(client, cluster, shared_workspace=options.shared_workspace)
