"""Where the batch's items run: joblib's loky processes locally, or a Ray / Dask cluster.

All three go through ``joblib.parallel_config`` so that the batch code is the same for each:
- ``loky`` (default): ``jobs`` local worker processes.
- ``ray``: ``ray.util.joblib.register_ray``; joins the cluster at ``address`` or ``$RAY_ADDRESS``
  (e.g. ``ray start --head`` on one node, ``ray start --address HEAD:6379`` on the others), else
  starts a local Ray with ``jobs`` CPUs, shut down afterwards.
- ``dask``: a ``distributed.Client`` for the scheduler at ``address`` or ``$DASK_SCHEDULER_ADDRESS``
  (``dask scheduler`` + ``dask worker tcp://HOST:8786 --nthreads 1`` per core), else a local
  cluster of ``jobs`` single-threaded worker processes, closed afterwards.
So ``RAY_ADDRESS=HEAD:6379 forceopt fit --split train --backend ray --jobs 64`` runs a split on a
Ray cluster without any other flag.
On a cluster, the batch folder and the dataset must be on a file system that every worker sees.
``pip install 'forceopt[cluster]'`` installs ray and dask[distributed].
"""

from __future__ import annotations

import contextlib
import os

from forceopt.errors import ForceoptError

BACKENDS = ("loky", "ray", "dask")


@contextlib.contextmanager
def backend_context(backend: str, jobs: int, address: str | None):
    """joblib settings for ``backend`` with ``jobs`` workers (-1: all local cores); yields the
    ``return_as`` mode of ``joblib.Parallel`` the backend supports."""
    if backend not in BACKENDS:
        raise ForceoptError(f"backend: unknown {backend!r}; choose one of {', '.join(BACKENDS)}")
    n_local = jobs if jobs > 0 else (os.cpu_count() or 1)
    with {"loky": _loky, "ray": _ray, "dask": _dask}[backend](jobs, n_local, address) as return_as:
        yield return_as


@contextlib.contextmanager
def _loky(jobs: int, n_local: int, address: str | None):
    import joblib

    with joblib.parallel_config(backend="loky", n_jobs=jobs):
        yield "generator_unordered"


@contextlib.contextmanager
def _ray(jobs: int, n_local: int, address: str | None):
    import joblib

    try:
        import ray
        from ray.util.joblib import register_ray
    except ImportError:
        raise ForceoptError("backend ray: ray is not installed (pip install 'forceopt[cluster]')") from None
    register_ray()
    started = not ray.is_initialized()
    if started:
        remote = address or os.environ.get("RAY_ADDRESS")
        # a running cluster has its own CPU count (ray.init refuses num_cpus when connecting)
        ray.init(address=remote, num_cpus=None if remote else n_local, include_dashboard=False,
                 log_to_driver=False)
    try:
        with joblib.parallel_config(backend="ray", n_jobs=jobs):
            yield "list"  # joblib's ray backend (a multiprocessing pool) returns lists only
    finally:
        if started:
            ray.shutdown()


@contextlib.contextmanager
def _dask(jobs: int, n_local: int, address: str | None):
    import joblib

    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError:
        raise ForceoptError("backend dask: dask[distributed] is not installed "
                            "(pip install 'forceopt[cluster]')") from None
    remote = address or dask.config.get("scheduler-address", None)  # also DASK_SCHEDULER_ADDRESS
    if remote:
        client, cluster = Client(remote), None
    else:
        cluster = LocalCluster(n_workers=n_local, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    try:
        with joblib.parallel_config(backend="dask", n_jobs=jobs):
            yield "generator_unordered"
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
