"""Independent branches of a network run at once, forward *and* backward, each on its own share of the cores.

Why: in the two-tower modes (joint, separate) the contact tower's and the force tower's encoder LSTMs
(3×512, input 3,648 wide at the paper's widths) are most of a training step, and they share nothing. One
LSTM after the other uses the cores through intra-op threads, which a batch-64 recurrence splits poorly
(small per-step GEMMs, a barrier per step) and which stall whenever the machine is shared (an OpenMP
team waits for its slowest, descheduled thread). Running the two LSTMs side by side, each with
``n // 2`` intra-op threads, keeps every core on one long sequential job.

torch's autograd engine runs all CPU backward work on the calling thread, so a custom
:class:`torch.autograd.Function` runs the branches' backward passes concurrently as well: its forward
builds each branch's graph in a worker thread (from detached inputs) and its backward calls
``torch.autograd.grad`` on every branch in its worker, returning the gradients of the inputs to the
outer engine (so the gradients of parameters passed as inputs accumulate there, as without the wrapper).
The numbers are those of the branches run one after the other (a test compares them).

A branch must be a pure function of its inputs: a tensor it reaches otherwise (a module's parameter)
gets no gradient, so pass the weights in. It must draw no random numbers (the workers would race for
the generator): dropout stays outside.
The outer graph can be back-propagated once (each branch's graph is freed by its backward), as with
``torch.utils.checkpoint``.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor

import torch

Branch = Callable[..., tuple[torch.Tensor, ...]]


class Branches:
    """A pool of ``n`` worker threads, each with ``threads`` intra-op threads (default: this process's
    intra-op threads // n, at least 1), created on first use.

    ``run(fns, inputs)``: ``fns[i](*inputs[i]) -> tuple of tensors`` for every i at once; returns the
    list of the branches' output tuples, differentiable w.r.t. ``inputs``.
    """

    def __init__(self, n: int = 2, threads: int | None = None):
        self.n = int(n)
        self.threads = threads
        self._pool: ThreadPoolExecutor | None = None
        self._lock = threading.Lock()

    def __getstate__(self):  # a copied or pickled model gets its own pool
        return {"n": self.n, "threads": self.threads}

    def __setstate__(self, state):
        self.__init__(state["n"], state["threads"])

    def _executor(self) -> ThreadPoolExecutor:
        with self._lock:
            if self._pool is None:
                main = torch.get_num_threads()
                per = self.threads or max(1, main // self.n)
                ready = threading.Barrier(self.n + 1)

                def init():
                    torch.get_num_threads()  # this thread's lazy OpenMP init first, so that
                    torch.set_num_threads(per)  # ... this setting is the one it keeps
                    ready.wait()

                self._pool = ThreadPoolExecutor(self.n, thread_name_prefix="learn-branch", initializer=init)
                for _ in range(self.n):  # start every worker now, while the main thread waits
                    self._pool.submit(lambda: None)
                ready.wait()
                torch.set_num_threads(main)  # set_num_threads also sets the process default: restore it
            return self._pool

    def map(self, fn: Callable, items: Sequence) -> list:
        if len(items) > self.n:
            raise ValueError(f"Branches: {len(items)} branches for a pool of {self.n}")
        return list(self._executor().map(fn, items))

    def run(self, fns: Sequence[Branch], inputs: Sequence[Sequence[torch.Tensor]]) -> list[tuple[torch.Tensor, ...]]:
        if not torch.is_grad_enabled():
            inference = torch.is_inference_mode_enabled()

            def call(i):
                with torch.inference_mode(inference), torch.no_grad():
                    return tuple(fns[i](*inputs[i]))

            return self.map(call, range(len(fns)))
        spec = _Spec(self, list(fns), [len(x) for x in inputs])
        outs = _Concurrent.apply(spec, *[t for x in inputs for t in x])
        res, k = [], 0
        for n in spec.n_out:
            res.append(tuple(outs[k:k + n]))
            k += n
        return res


class _Spec:
    """What :class:`_Concurrent` needs besides tensors (autograd.Function takes it as a plain argument)."""

    def __init__(self, branches, fns, n_in):
        self.branches, self.fns, self.n_in = branches, fns, n_in
        self.n_out: list[int] = []


class _Concurrent(torch.autograd.Function):
    @staticmethod
    def forward(ctx, spec: _Spec, *flat):
        groups, k = [], 0
        for n in spec.n_in:
            groups.append([x.detach().requires_grad_(x.requires_grad) for x in flat[k:k + n]])
            k += n

        def fwd(i):
            with torch.enable_grad():
                return tuple(spec.fns[i](*groups[i]))

        outs = spec.branches.map(fwd, range(len(spec.fns)))
        spec.n_out = [len(o) for o in outs]
        ctx.spec, ctx.groups, ctx.outs = spec, groups, outs
        ctx.set_materialize_grads(False)
        return tuple(o.detach() for br in outs for o in br)

    @staticmethod
    def backward(ctx, *grads):
        spec, groups, outs = ctx.spec, ctx.groups, ctx.outs
        per, k = [], 0
        for n in spec.n_out:
            per.append(grads[k:k + n])
            k += n

        def bwd(i):
            xs = groups[i]
            pairs = [(o, g) for o, g in zip(outs[i], per[i]) if g is not None and o.requires_grad]
            wrt = [x for x in xs if x.requires_grad]
            if not pairs or not wrt:
                return [None] * len(xs)
            got = iter(torch.autograd.grad([o for o, _ in pairs], wrt, [g for _, g in pairs], allow_unused=True))
            return [next(got) if x.requires_grad else None for x in xs]

        res = spec.branches.map(bwd, range(len(outs)))
        ctx.outs = ctx.groups = None  # the branches' graphs are spent
        return (None, *[g for r in res for g in r])
