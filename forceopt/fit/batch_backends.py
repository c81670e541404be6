"""Where the batch's items run: joblib's loky processes locally, or a Ray / Dask cluster.

All three go through ``joblib.parallel_config`` so that the batch code is the same for each:
- ``loky`` (default): ``jobs`` local worker processes.
- ``ray``: ``ray.util.joblib.register_ray``; joins the cluster at ``address`` (or ``RAY_ADDRESS``,
  read by ``ray.init``), else starts a local Ray with ``jobs`` CPUs, shut down afterwards.
- ``dask``: a ``distributed.Client`` for the scheduler at ``address``, else a local cluster of
  ``jobs`` single-threaded worker processes, closed afterwards.
On a cluster, the batch folder and the dataset must be on a file system that every worker sees.
``pip install 'forceopt[cluster]'`` installs ray and dask[distributed].
"""

from __future__ import annotations

import contextlib

from forceopt.errors import ForceoptError

BACKENDS = ("loky", "ray", "dask")


@contextlib.contextmanager
def backend_context(backend: str, jobs: int, address: str | None):
    """joblib settings for ``backend``; yields the ``return_as`` mode the backend supports."""
    import joblib

    if backend not in BACKENDS:
        raise ForceoptError(f"backend: unknown {backend!r}; choose one of {', '.join(BACKENDS)}")
    if backend == "loky":
        with joblib.parallel_config(backend="loky", n_jobs=jobs):
            yield "generator_unordered"
    elif backend == "ray":
        try:
            import ray
            from ray.util.joblib import register_ray
        except ImportError:
            raise ForceoptError("backend ray: ray is not installed (pip install 'forceopt[cluster]')") from None
        register_ray()
        started = not ray.is_initialized()
        if started:
            ray.init(address=address, num_cpus=None if address else jobs, include_dashboard=False,
                     log_to_driver=False)
        try:
            with joblib.parallel_config(backend="ray", n_jobs=jobs):
                yield "list"  # joblib's ray backend (a multiprocessing pool) returns lists only
        finally:
            if started:
                ray.shutdown()
    else:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ForceoptError("backend dask: dask[distributed] is not installed "
                                "(pip install 'forceopt[cluster]')") from None
        if address:
            client = Client(address)
        else:
            client = Client(LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                                         dashboard_address=None))
        try:
            with joblib.parallel_config(backend="dask", n_jobs=jobs):
                yield "generator_unordered"
        finally:
            cluster = client.cluster
            client.close()
            if cluster is not None and not address:
                cluster.close()
