"""The differentiable one-frame step: a torch function over any backend, with a choice of gradient.

``DifferentiableStep(grad=...)(bodies, state, forces, contacts) -> next_state`` advances B bodies
by one video frame, differentiably w.r.t. the state (B, 13), forces (B, K, 3) and contacts (B, K, 3)
(or (K, 3) shared). Calling it frame after frame gives reverse mode through time. This is what the
fit and ``learn`` share.

Gradients:
- ``"exact"``: autograd through the torch backend; exact to rounding.
- ``"central"``: the paper's eq. 2 — central differences with steps ``FDSteps`` (h_s = h_f = 0.01,
  h_c = 0.05 by default) on the chosen backend (PyBullet by default), all 87·B perturbed frames in
  one backend call; the backward is the Jacobian-transpose product.
- ``"authors"``: the authors' release — one-sided differences with a random sign per input
  (44 steps per frame), signs drawn from a ``torch.Generator`` (pass one, or a seed).

The FD schemes compute on the CPU in float64 and return on the input's device and dtype; the exact
scheme computes wherever the torch backend does (see :class:`forceopt.sim.torch_backend.TorchSimulator`).
"""

from __future__ import annotations

import numpy as np
import torch

from forceopt.errors import ForceoptError
from forceopt.sim.bodies import BodyBatch
from forceopt.sim.finite_diff import FDSteps, authors_frame_jacobians, fd_frame_jacobians

GRADS = ("exact", "central", "authors")
FD_BACKENDS = ("pybullet", "torch")


class JacobianStep(torch.autograd.Function):
    """``JacobianStep.apply(state (B, 13), forces (B, K, 3), contacts (B, K, 3) or (K, 3), jac_fn)`` ->
    next_state (B, 13): ``jac_fn(s, f, c)`` (float64 numpy, contacts (B, K, 3)) returns the frames'
    :class:`forceopt.sim.finite_diff.FrameJacobian` in the forward (finite differences here, or
    :class:`forceopt.sim.fd_workers.FDWorkers`); the backward is the Jacobian-transpose product."""

    @staticmethod
    def forward(ctx, state, forces, contacts, jac_fn):
        shared = contacts.dim() == 2
        b, k = forces.shape[0], forces.shape[1]
        c = contacts.detach().cpu().double().numpy()
        jac = jac_fn(state.detach().cpu().double().numpy(), forces.detach().cpu().double().numpy(),
                     np.broadcast_to(c, (b, k, 3)) if shared else c)
        ctx.shared = shared
        ctx.meta = (state.dtype, state.device, forces.shape, contacts.shape)
        ctx.jac = jac
        return torch.from_numpy(np.ascontiguousarray(jac.next_state)).to(dtype=state.dtype, device=state.device)

    @staticmethod
    def backward(ctx, grad_out):
        dtype, device, f_shape, c_shape = ctx.meta
        g = grad_out.detach().cpu().double().numpy()  # (B, 13)
        j = ctx.jac
        gs = np.einsum("bi,bij->bj", g, j.d_state)
        gf = np.einsum("bi,bij->bj", g, j.d_force).reshape(f_shape)
        gc = np.einsum("bi,bij->bj", g, j.d_contact).reshape(f_shape)
        if ctx.shared:
            gc = gc.sum(0)

        def back(x):
            return torch.from_numpy(np.ascontiguousarray(x)).to(dtype=dtype, device=device)

        return back(gs), back(gf), back(gc).reshape(c_shape), None


class DifferentiableStep:
    """One video frame of B bodies as a differentiable torch function (see the module docstring).

    Args:
        grad: "exact" | "central" | "authors".
        backend: the backend of the FD schemes, "pybullet" (default) or "torch"; "exact" always
            uses the torch backend.
        fd_steps: FD steps (default the paper's, ``FDSteps()``).
        generator: the ``torch.Generator`` the "authors" scheme draws its signs from; or ``seed``.
    """

    def __init__(self, grad: str = "exact", backend: str | None = None, fd_steps: FDSteps | None = None,
                 generator: torch.Generator | None = None, seed: int | None = None):
        from forceopt.sim import make_simulator

        if grad not in GRADS:
            raise ForceoptError(f"grad: unknown scheme {grad!r}; valid: {', '.join(GRADS)}")
        if grad == "exact":
            if backend not in (None, "torch"):
                raise ForceoptError(f"backend: the exact gradient is the torch backend's, got {backend!r}")
            backend = "torch"
        backend = backend or "pybullet"
        if grad != "exact" and backend not in FD_BACKENDS:
            raise ForceoptError(f"backend: unknown FD backend {backend!r}; valid: {', '.join(FD_BACKENDS)}")
        if grad == "authors" and generator is None:
            if seed is None:
                raise ForceoptError("generator: the 'authors' scheme draws random signs; pass a "
                                    "torch.Generator or a seed")
            generator = torch.Generator().manual_seed(int(seed))
        self.grad, self.backend_name = grad, backend
        self.fd_steps = fd_steps or FDSteps()
        self.generator = generator
        self.sim = (make_simulator("torch") if grad == "exact"
                    else make_simulator(backend))

    def __call__(self, bodies: BodyBatch, state: torch.Tensor, forces: torch.Tensor,
                 contacts: torch.Tensor) -> torch.Tensor:
        """state (B, 13), forces (B, K, 3) N world, contacts (B, K, 3) or (K, 3) m object frame ->
        next state (B, 13) on the state's device, in its dtype."""
        if not isinstance(bodies, BodyBatch):
            raise ForceoptError(f"bodies: expected a BodyBatch, got {type(bodies).__name__}")
        for name, x in (("state", state), ("forces", forces), ("contacts", contacts)):
            if not isinstance(x, torch.Tensor):
                raise ForceoptError(f"{name}: expected a torch tensor, got {type(x).__name__}")
        if forces.dim() != 3 or forces.shape[-1] != 3:
            raise ForceoptError(f"forces: expected shape (B, K, 3), got {tuple(forces.shape)}")
        if self.grad == "exact":
            return self.sim.rollout(bodies, state, forces[:, None], contacts).states[:, 1]
        if not (torch.is_grad_enabled() and any(x.requires_grad for x in (state, forces, contacts))):
            from forceopt.sim.finite_diff import _step_numpy  # no gradient wanted: just the step

            out = _step_numpy(self.sim, bodies.to(device="cpu", dtype=torch.float64), state, forces, contacts)
            return torch.from_numpy(out).to(dtype=state.dtype, device=state.device)
        sim, steps, cpu_bodies = self.sim, self.fd_steps, bodies.to(device="cpu", dtype=torch.float64)
        if self.grad == "central":
            def jac_fn(s, f, c):
                return fd_frame_jacobians(sim, cpu_bodies, s, f, c, steps)
        else:
            gen = self.generator

            def jac_fn(s, f, c):
                return authors_frame_jacobians(sim, cpu_bodies, s, f, c, gen, steps)
        return JacobianStep.apply(state, forces, contacts, jac_fn)
