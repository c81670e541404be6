"""The net wrench split over the contacts, in torch, batched and differentiable.

The same problem as :func:`forceopt.wrench.distribute_wrench` (DESIGN §7: motion fixes only the net
wrench; the split is a prior): the minimum-norm forces that reproduce the wrench, every finger pushing
inside its Coulomb cone. Posed in each contact's local frame (n, t1, t2), f_i = a_i n + b_i t1 + c_i t2,
in units of ``force_scale`` (forces) and ``length_scale`` (lever arms), with A the grasp map of the local
forces x and ŵ the scaled wrench:

    min_x  ½‖x‖² + (ρ/2)‖A x − ŵ‖²   subject to  ‖(b_i, c_i)‖ ≤ μ a_i.

The penalty ρ in place of an equality keeps the problem solvable when no cone-respecting forces reproduce
the wrench (then the split is the best compromise, as ``distribute_wrench``'s penalty fallback); a
reproducible wrench is matched to ~‖y‖/ρ. It is solved through its dual, an unconstrained concave
problem in 6 numbers:

    max_y  ŵᵀy − ½‖Π(Aᵀy)‖² − ‖y‖²/(2ρ),     x* = Π(Aᵀy*),

Π the projection onto the cones (closed form), by semismooth Newton with a backtracking line search: a
6×6 system per problem and step, ~10 steps, and the forces lie exactly in the cones (on their boundary
where friction is at its limit). Written by hand because no torch library solves batches of small SOCPs
with gradients (cvxpylayers calls a CPU solver per problem through diffcp; a log-barrier Newton on the
primal, tried first, needed ~8× the steps).

Soft cones (``slack`` s ∈ (0, 1]): the cone constraint becomes a penalty κ/2·d(x, cones)² with s = 1/(1+κ),
so any wrench a grasp map of full rank can exert is reproduced, the forces leaving their cones only as far
as it needs (a contact predicted a little off still holds the object). The dual keeps its form with
x*(v) = Π(v) + s·(v − Π(v)) (the prox of ½‖x‖² + κ/2·d², closed form because Π(x*) = Π(v)) and the conjugate
½‖Π(v)‖² + s/2·‖v − Π(v)‖²; s = 0 is the hard cones above, s = 1 no cones at all (pulling allowed).

Gradient: implicit differentiation of the dual's optimality condition F(y; θ) = ŵ − AΠ(Aᵀy) − y/ρ = 0:
dy*/dθ = H⁻¹ ∂F/∂θ with H = A J Aᵀ + I/ρ (J the projection's Jacobian at the solution). It is computed
as one Newton step from the detached solution with a detached H, whose first derivative is exactly the
implicit one (its value is kept at y*), then x = Π(Aᵀy) by autograd, A and ŵ carrying θ.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

RHO = 1e6  # wrench penalty: a reproducible wrench is matched to ~‖y‖/ρ (units of force_scale)
# ρ is continued up to RHO: a grasp that cannot exert the wrench (early in training, contacts near the
# centre) has a dual solution ~ρ·residual, which Newton from y = 0 reaches in hundreds of damped steps at
# once, in a few per stage
RHOS = (1.0, 1e3, RHO)
NEWTON_MAX = 60  # per penalty of the continuation
DIRECT_STEPS = 10  # from a warm start
TOL = 1e-13  # on ‖∇‖∞ of the dual relative to 1 + ‖y‖∞ (the forces' size where no split reproduces the wrench)
_STEPS = 0.5 ** torch.arange(0, 20, dtype=torch.float64)  # backtracking candidates


def contact_frames(normals: torch.Tensor) -> torch.Tensor:
    """(..., K, 3) unit inward normals -> (..., K, 3, 3) rotations whose columns are (n, t1, t2).

    The tangent basis jumps where the reference axis switches, but the split does not: its problem is
    symmetric about each normal, so the forces are the same for any tangent basis."""
    n = normals
    ex = torch.tensor([1.0, 0.0, 0.0], dtype=n.dtype, device=n.device)
    ey = torch.tensor([0.0, 1.0, 0.0], dtype=n.dtype, device=n.device)
    ref = torch.where(n[..., :1].abs() < 0.9, ex, ey)
    t1 = torch.linalg.cross(n, ref)
    t1 = t1 / t1.norm(dim=-1, keepdim=True)
    t2 = torch.linalg.cross(n, t1)
    return torch.stack([n, t1, t2], -1)


def local_grasp_map(lever_arms: torch.Tensor, frames: torch.Tensor) -> torch.Tensor:
    """(B, K, 3) lever arms, (B, K, 3, 3) frames -> A (B, 6, 3K): ``[F; τ] = A @ x`` for local forces x."""
    torques = torch.linalg.cross(lever_arms[..., :, None].expand_as(frames), frames, dim=-2)  # r × each axis
    blocks = torch.cat([frames, torques], -2)  # (B, K, 6, 3)
    return blocks.permute(0, 2, 1, 3).reshape(blocks.shape[0], 6, -1)


def _cone_coords(A: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """(B, K, 3) v = Aᵀy, the point each contact's cone projection starts from, for A (B, 6, 3K), y (B, 6)."""
    return (A.transpose(1, 2) @ y[..., None])[..., 0].reshape(A.shape[0], -1, 3)


def project_to_cones(v: torch.Tensor, mu: float) -> torch.Tensor:
    """(..., 3) local (a, b, c) -> the closest point of the cone ‖(b, c)‖ ≤ μ a (Euclidean)."""
    a, u = v[..., :1], v[..., 1:]
    nu = (u * u).sum(-1, keepdim=True).add(1e-300).sqrt()
    t = (a + mu * nu) / (1 + mu * mu)  # the boundary ray's coordinate
    edge = torch.cat([t, mu * t * u / nu], -1)
    inside = nu <= mu * a
    polar = mu * nu <= -a
    return torch.where(inside, v, torch.where(polar, torch.zeros_like(v), edge))


def _projection_jacobian(v: torch.Tensor, mu: float) -> torch.Tensor:
    """(..., 3, 3) a generalised Jacobian of :func:`project_to_cones` at v (..., 3)."""
    a, u = v[..., 0], v[..., 1:]
    nu = (u * u).sum(-1).add(1e-300).sqrt()
    uh = u / nu[..., None]
    c = 1.0 / (1 + mu * mu)
    t = (a + mu * nu) * c
    eye2 = torch.eye(2, dtype=v.dtype, device=v.device)
    uu = uh[..., :, None] * uh[..., None, :]
    top = torch.cat([torch.full_like(a, c)[..., None], c * mu * uh], -1)  # (..., 3)
    low = torch.cat([c * mu * uh[..., :, None], c * mu * mu * uu + (mu * t / nu)[..., None, None] * (eye2 - uu)], -1)
    edge = torch.cat([top[..., None, :], low], -2)
    inside = (nu <= mu * a)[..., None, None]
    polar = (mu * nu <= -a)[..., None, None]
    eye3 = torch.eye(3, dtype=v.dtype, device=v.device).expand_as(edge)
    return torch.where(inside, eye3, torch.where(polar, torch.zeros_like(edge), edge))


def _forces_at(v, mu, slack):
    """(..., 3) the split's local forces x*(v): the cone projection, plus ``slack`` of the rest."""
    x = project_to_cones(v, mu)
    return x if slack == 0 else x + slack * (v - x)


def _dual(y, v, w, mu, rho=RHO, slack=0.0):
    """The dual objective (B,) at y (B, 6) with v = Aᵀy as (B, K, 3)."""
    x = project_to_cones(v, mu)
    conj = 0.5 * (x * x).flatten(1).sum(-1)
    if slack:
        conj = conj + 0.5 * slack * ((v - x) ** 2).flatten(1).sum(-1)
    return (w * y).sum(-1) - conj - 0.5 / rho * (y * y).sum(-1)


def _residual(y, A, w, mu, rho=RHO, slack=0.0):
    """F (B, 6) = the dual's gradient ŵ − A x*(Aᵀy) − y/ρ; differentiable in A, w (and y)."""
    x = _forces_at(_cone_coords(A, y), mu, slack)
    return w - (A @ x.flatten(1)[..., None])[..., 0] - y / rho


def _dual_hessian(y, A, mu, rho=RHO, slack=0.0):
    """(B, 6, 6) H = A J Aᵀ + I/ρ (minus the dual's generalised Hessian), positive definite; J the
    Jacobian of x*, J_Π + s·(I − J_Π)."""
    b, k = A.shape[0], A.shape[2] // 3
    J = _projection_jacobian(_cone_coords(A, y), mu)  # (B, K, 3, 3)
    if slack:
        J = J + slack * (torch.eye(3, dtype=J.dtype, device=J.device) - J)
    Ab = A.reshape(b, 6, k, 3).permute(0, 2, 1, 3)  # (B, K, 6, 3)
    H = (Ab @ J @ Ab.transpose(-1, -2)).sum(1)
    return H + torch.eye(6, dtype=A.dtype, device=A.device) / rho


def _converged(y, A, w, mu, rho, slack=0.0):
    g = _residual(y, A, w, mu, rho, slack)
    return g, g.abs().amax(-1) < TOL * (1 + y.abs().amax(-1))


@torch.no_grad()
def _newton(y, A, w, mu, rhos, max_steps, slack=0.0):
    """Semismooth Newton on the dual from y (B, 6), through the penalties ``rhos``."""
    b, k = A.shape[0], A.shape[2] // 3
    steps = _STEPS.to(A.device)
    for rho in rhos:
        for _ in range(max_steps):
            g, done = _converged(y, A, w, mu, rho, slack)
            if bool(done.all()):
                break
            d = torch.linalg.solve(_dual_hessian(y, A, mu, rho, slack), g)  # ascent direction
            v0, dv = _cone_coords(A, y), _cone_coords(A, d)
            # the dual along the ray for every candidate step at once (v is linear in the step)
            yy = y[:, None] + steps[None, :, None] * d[:, None]  # (B, S, 6)
            vv = v0[:, None] + steps[None, :, None, None] * dv[:, None]  # (B, S, K, 3)
            phi = _dual(yy.reshape(-1, 6), vv.reshape(-1, k, 3), w.repeat_interleave(len(steps), 0), mu,
                        rho, slack).reshape(b, -1)
            phi0 = _dual(y, v0, w, mu, rho, slack)
            slope = (g * d).sum(-1)
            ok = phi >= phi0[:, None] + 1e-4 * steps[None] * slope[:, None]
            # near the solution rounding in the dual's value decides Armijo's test: take the full step
            ok |= (g.abs().amax(-1) < 1e-8)[:, None] & (steps[None] == 1.0)
            first = torch.where(ok.any(1), ok.to(torch.int8).argmax(1), len(steps))
            alpha = torch.cat([steps, steps.new_zeros(1)])[first]
            y = y + alpha[:, None] * d
    return y


@torch.no_grad()
def _solve(A, w, mu, y0=None, slack=0.0):
    """The dual's solution y* (B, 6) for A (B, 6, 3K), w (B, 6). From a warm start ``y0`` (B, 6) (a
    nearby problem's dual, e.g. the previous frame's), Newton at RHO; the problems it leaves unconverged,
    and all without ``y0``, through the continuation :data:`RHOS` from y = 0."""
    todo = torch.ones(len(w), dtype=torch.bool, device=w.device)
    y = torch.zeros_like(w)
    if y0 is not None:
        y = _newton(y0.clone(), A, w, mu, (RHO,), DIRECT_STEPS, slack)
        todo = ~_converged(y, A, w, mu, RHO, slack)[1]
    rows = torch.nonzero(todo).flatten()
    if len(rows):
        y = y.index_copy(0, rows, _newton(torch.zeros_like(w[rows]), A[rows], w[rows], mu, RHOS, NEWTON_MAX,
                                          slack))
    return y


@dataclass(frozen=True, eq=False)
class Split:
    """forces: (B, K, 3) N world (differentiable); dual: (B, 6) the dual solution (detached), the warm
    start of a nearby problem (the next frame's)."""

    forces: torch.Tensor
    dual: torch.Tensor


def split_wrench(wrench: torch.Tensor, lever_arms: torch.Tensor, normals: torch.Tensor, mu: float,
                 force_scale: torch.Tensor, length_scale: torch.Tensor, warm: torch.Tensor | None = None,
                 slack: float = 0.0) -> Split:
    """Minimum-norm pushing forces inside the friction cones that exert ``wrench``.

    Args:
        wrench: (B, 6) [F N; τ N·m about the COM], world frame.
        lever_arms: (B, K, 3) m, contact minus COM, world frame; normals (B, K, 3) unit, inward, world.
        mu: friction coefficient; force_scale (B,) N and length_scale (B,) m: the problem's units
            (m·|g| and the object's radius), so its tolerances mean the same for every object.
        warm: (B, 6) a nearby problem's :attr:`Split.dual` to start from (the same solution to the
            solver's tolerance, in a few steps), or None.
        slack: 0 (hard cones) or s ∈ (0, 1]: soft cones, a force's part outside its cone weighted 1/s
            (module docstring).
    Returns:
        :class:`Split`; the forces are differentiable in every tensor argument (implicit gradient, module
        docstring) and computed in float64.
    """
    dtype = wrench.dtype
    wrench, lever_arms, normals = wrench.double(), lever_arms.double(), normals.double()
    fs, ls = force_scale.double()[:, None], length_scale.double()[:, None]
    frames = contact_frames(normals)
    A = local_grasp_map(lever_arms / ls[..., None], frames)
    w = torch.cat([wrench[:, :3] / fs, wrench[:, 3:] / (fs * ls)], -1)
    if not 0.0 <= slack <= 1.0:
        raise ValueError(f"slack: must be in [0, 1], got {slack}")
    y_star = _solve(A.detach(), w.detach(), mu, None if warm is None else warm.detach().double(), slack)
    y = y_star
    if torch.is_grad_enabled() and (A.requires_grad or w.requires_grad):
        with torch.no_grad():
            H = _dual_hessian(y, A, mu, RHO, slack)
        step = torch.linalg.solve(H, _residual(y, A, w, mu, RHO, slack))
        y = y + (step - step.detach())  # the implicit derivative; the value stays y*
    x = _forces_at(_cone_coords(A, y), mu, slack)
    return Split(((frames @ x[..., None])[..., 0] * fs[..., None]).to(dtype), y_star)
