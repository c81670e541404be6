"""A pool of worker processes for central-difference PyBullet Jacobians: ``n`` cores share the
perturbed rollouts of a batch of frames (PyBullet is single-threaded).

:class:`FDWorkers` gives the :class:`forceopt.sim.finite_diff.FrameJacobian` of B frames of mixed
objects, as :func:`forceopt.sim.finite_diff.fd_frame_jacobians` in this process would; feed it to
:class:`forceopt.sim.differentiable.JacobianStep` for a differentiable step.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import weakref
from collections.abc import Sequence

import numpy as np
import torch

from forceopt.sim.base import SimConfig
from forceopt.sim.bodies import BodyBatch
from forceopt.sim.finite_diff import FDSteps, FrameJacobian, fd_frame_jacobians


class FDWorkers:
    """Central-difference Jacobians (``forceopt.sim.finite_diff.fd_frame_jacobians`` on PyBullet) of a
    batch, its rows split over ``n`` worker processes that each own a PyBullet client and the objects'
    bodies (``learn``'s ``SimLayerConfig.fd_workers``): ``n`` cores share the PyBullet work. Each frame's
    87 perturbed steps run where its row is, rows sorted by object; each frame is stepped on its own, so
    the result is the in-process one bit for bit however the rows are split.

    Args:
        objects: the objects that ``index`` rows point into; sim_config: the dataset's SimConfig;
        steps: the FD steps; n: processes.
    """

    def __init__(self, objects: Sequence, sim_config: SimConfig, steps: FDSteps, n: int):
        # spawn, not fork: the parent holds OpenMP threads and PyBullet clients a fork would inherit
        self.n = int(n)
        with _sigint_ignored():
            self._pool = multiprocessing.get_context("spawn").Pool(
                self.n, initializer=_worker_init, initargs=(list(objects), sim_config, steps))
        weakref.finalize(self, self._pool.terminate)

    def jacobians(self, index: np.ndarray, s: np.ndarray, f: np.ndarray, c: np.ndarray) -> FrameJacobian:
        """index (B,) object-table rows; s (B, 13), f (B, K, 3) N world, c (B, K, 3) m object frame (float64)
        -> the FrameJacobian of the B frames, as ``fd_frame_jacobians`` in this process would give."""
        order = np.argsort(index, kind="stable")  # an object's rows together: the backend batches by object
        parts = [p for p in np.array_split(order, self.n) if len(p)]
        res = self._pool.starmap(_worker_jacobians, [(index[p], s[p], f[p], c[p]) for p in parts])
        back = np.argsort(order, kind="stable")
        value = np.concatenate([r.next_state for r in res])[back]
        jac = np.concatenate([np.concatenate([r.d_state, r.d_force, r.d_contact], axis=2) for r in res])[back]
        # the memory layout fd_frame_jacobians leaves (a transposed (N, n_in, 13) array): the backward's
        # einsum sums in a layout-dependent order, and this keeps its gradient the in-process one to the bit
        jac = np.ascontiguousarray(jac.transpose(0, 2, 1)).transpose(0, 2, 1)
        k = f.shape[1]
        return FrameJacobian(value, jac[:, :, :13], jac[:, :, 13:13 + 3 * k], jac[:, :, 13 + 3 * k:])


@contextlib.contextmanager
def _sigint_ignored():
    """SIGINT ignored while worker processes start: they inherit the disposition (an ignored signal stays
    ignored across exec, and Python then installs no KeyboardInterrupt handler). Ctrl-C reaches the whole
    process group; the parent alone stops the run, with one line, and ends the pool — the workers used to
    print a traceback each, from wherever the interrupt found them (even mid-import)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():  # only the main thread may set it
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


_WORKER: dict = {}  # per worker process: its simulator, bodies and steps (set once by _worker_init)


def _worker_init(objects, sim_config, steps):
    from forceopt.sim import make_simulator

    torch.set_num_threads(1)  # PyBullet is single-threaded; the parent owns the cores' other work
    _WORKER.update(sim=make_simulator("pybullet"), bodies=BodyBatch.from_objects(objects, sim_config).to(
        device="cpu", dtype=torch.float64), steps=steps)


def _worker_jacobians(index, s, f, c) -> FrameJacobian:
    w = _WORKER
    return fd_frame_jacobians(w["sim"], w["bodies"][torch.as_tensor(index)], s, f, c, w["steps"])
