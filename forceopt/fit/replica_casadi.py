"""The replica integrator written in CasADi symbols: one video frame, with its exact Jacobians.

This transcribes, substep by substep, what PyBullet's btMultiBody does for a free body (DESIGN.md §4)
so that IPOPT and least_squares get *exact* derivatives at C speed (a frame and its three Jacobians
evaluate in tens of µs; torch autograd through the same steps costs milliseconds). One substep of dt,
forces held over the frame (zero-order hold), contact points fixed on the body:

1. v ← v + (ΣF/m + g)·dt
2. ω ← ω + I_w⁻¹(τ − ω × I_w ω)·dt,  I_w = R I Rᵀ at the start of the step, τ = Σ (R c_i) × F_i
3. p ← p + v·dt
4. q ← normalise(exp(ω·dt) ⊗ q)   (world-frame ω, left multiplication, quaternions xyzw)

Not replicated: Bullet's ±100 clamp of v and ω components and its 0.25π-per-step angular limit (a
hand-held object is orders of magnitude below both); the authors' compatibility conventions
(:class:`forceopt.sim.base.CompatConfig`) — use the PyBullet model for those.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from forceopt.errors import ForceoptError
from forceopt.objects.rigid import RigidObject
from forceopt.sim.base import N_CONTACTS, STATE_DIM, SimConfig

# Below this |ω| (rad/s) the exponential map uses its Taylor series, as Bullet does.
_SMALL_ANGULAR_SPEED = 1e-3


def _quat_mul(a, b):
    """Hamilton product a ⊗ b of (4,) xyzw quaternions (CasADi column vectors)."""
    ax, ay, az, aw = a[0], a[1], a[2], a[3]
    bx, by, bz, bw = b[0], b[1], b[2], b[3]
    return ca.vertcat(
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def quat_to_rotmat_sx(q):
    """(3, 3) rotation of the unit quaternion q (4,) xyzw (normalised here, so any q ≠ 0 works)."""
    q = q / ca.norm_2(q)
    x, y, z, w = q[0], q[1], q[2], q[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        ca.horzcat(2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        ca.horzcat(2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
    )


def _exp_quat(omega, dt):
    """Unit quaternion (4,) xyzw of the rotation ω·dt (ω world frame, rad/s), Bullet's formula."""
    speed = ca.norm_2(omega)
    small = speed < _SMALL_ANGULAR_SPEED
    # Guard the exact branch's division so that its (discarded) value and derivatives stay finite.
    safe = ca.if_else(small, 1.0, speed)
    scale = ca.if_else(small, 0.5 * dt - dt**3 / 48.0 * speed**2, ca.sin(0.5 * safe * dt) / safe)
    return ca.vertcat(omega * scale, ca.cos(0.5 * speed * dt))


def _substep(state, forces, contacts, mass, inertia, inertia_inv, gravity, dt):
    p, q, v, w = state[0:3], state[3:7], state[7:10], state[10:13]
    R = quat_to_rotmat_sx(q)
    net_force = ca.DM.zeros(3)
    torque = ca.DM.zeros(3)
    for i in range(N_CONTACTS):
        f_i = forces[3 * i:3 * i + 3]
        net_force = net_force + f_i
        torque = torque + ca.cross(R @ contacts[3 * i:3 * i + 3], f_i)
    I_w = R @ inertia @ R.T
    I_w_inv = R @ inertia_inv @ R.T
    v = v + (net_force / mass + gravity) * dt
    w = w + I_w_inv @ (torque - ca.cross(w, I_w @ w)) * dt
    p = p + v * dt
    q = _quat_mul(_exp_quat(w, dt), q)
    q = q / ca.norm_2(q)
    return ca.vertcat(p, q, v, w)


def build_frame_functions(substeps: int, dt: float) -> tuple[ca.Function, ca.Function, ca.Function]:
    """CasADi functions of one video frame of ``substeps`` substeps of ``dt`` s.

    ``step(state (13), forces (15), contacts (15), mass, inertia (3,3), inertia_inv (3,3), gravity (3))
    -> next_state (13)`` and ``jac(...) -> (next_state (13), d_state (13,13), d_force (13,15),
    d_contact (13,15))``; ``substep(...) -> next_state (13)`` after one substep of ``dt`` (what both
    are built from). Forces are (K, 3) world frame N flattened row-major; contacts (K, 3) object
    frame m, flattened the same way.
    """
    s = ca.SX.sym("state", STATE_DIM)
    f = ca.SX.sym("forces", 3 * N_CONTACTS)
    c = ca.SX.sym("contacts", 3 * N_CONTACTS)
    m = ca.SX.sym("mass")
    I = ca.SX.sym("inertia", 3, 3)
    I_inv = ca.SX.sym("inertia_inv", 3, 3)
    g = ca.SX.sym("gravity", 3)
    args = [s, f, c, m, I, I_inv, g]
    names = ["state", "forces", "contacts", "mass", "inertia", "inertia_inv", "gravity"]
    nxt = _substep(s, f, c, m, I, I_inv, g, dt)
    sub = ca.Function("substep", args, [nxt, ca.jacobian(nxt, s), ca.jacobian(nxt, f), ca.jacobian(nxt, c)])
    sub_value = ca.Function("substep_value", args, [nxt])
    # Chain the substeps at the MX level: the frame's Jacobians are products of the substeps'
    # (13×13 times 13×43), far cheaper than one SX Jacobian of the unrolled frame (~160k operations).
    sm, fm, cm = ca.MX.sym("state", STATE_DIM), ca.MX.sym("forces", 3 * N_CONTACTS), ca.MX.sym("contacts", 3 * N_CONTACTS)
    mm, Im, Iim, gm = ca.MX.sym("mass"), ca.MX.sym("inertia", 3, 3), ca.MX.sym("inertia_inv", 3, 3), ca.MX.sym("gravity", 3)
    out, d_s, d_f, d_c = sm, ca.MX.eye(STATE_DIM), ca.MX.zeros(STATE_DIM, 3 * N_CONTACTS), ca.MX.zeros(STATE_DIM, 3 * N_CONTACTS)
    step_out = sm
    for _ in range(substeps):
        out, A, B, C = sub(out, fm, cm, mm, Im, Iim, gm)
        d_s, d_f, d_c = A @ d_s, A @ d_f + B, A @ d_c + C
    for _ in range(substeps):
        step_out = sub_value(step_out, fm, cm, mm, Im, Iim, gm)
    margs = [sm, fm, cm, mm, Im, Iim, gm]
    # expand(): one flat SX graph each, evaluated by CasADi's virtual machine without MX call overhead.
    step = ca.Function("frame_step", margs, [step_out], names, ["next_state"]).expand()
    jac = ca.Function("frame_jac", margs, [out, d_s, d_f, d_c], names,
                      ["next_state", "d_state", "d_force", "d_contact"]).expand()
    return step, jac, sub_value


@dataclass(frozen=True)
class FrameLinearisation:
    """One frame's step and its Jacobians (same fields as ``forceopt.sim.finite_diff.FrameJacobian``).

    next_state (13,); d_state (13, 13); d_force (13, 15) w.r.t. forces (K, 3) flattened row-major,
    world frame; d_contact (13, 15) w.r.t. contacts (K, 3) object frame, flattened row-major.
    """

    next_state: np.ndarray
    d_state: np.ndarray
    d_force: np.ndarray
    d_contact: np.ndarray


class CasadiReplicaModel:
    """Exact frame dynamics of one object under one :class:`SimConfig` (SI, zero-order hold).

    Pure apart from the compiled CasADi functions it holds (built once per instance, ~0.1 s), so it
    pickles by rebuilding them.
    """

    name = "replica"

    def __init__(self, obj: RigidObject, config: SimConfig):
        if config.compat is not None:
            raise ForceoptError("sim: the replica fit model is SI + zero-order hold only; "
                                "use --sim pybullet for the authors' compatibility conventions")
        self.obj = obj
        self.config = config
        self._params = (float(obj.mass), np.asarray(obj.inertia, float), np.asarray(obj.inertia_inv, float),
                        np.asarray(config.effective_gravity(), float))
        self._step, self._jac, self._substep = build_frame_functions(config.substeps, config.dt)

    def __getstate__(self):
        return {"obj": self.obj, "config": self.config}

    def __setstate__(self, d):
        self.__init__(d["obj"], d["config"])

    def step(self, state: np.ndarray, forces: np.ndarray, contacts: np.ndarray) -> np.ndarray:
        """Next frame's state (13,) from state (13,), forces (K, 3) N world, contacts (K, 3) object."""
        out = self._step(state, np.ravel(forces), np.ravel(contacts), *self._params)
        return np.asarray(out, float).ravel()

    def substep_states(self, states: np.ndarray, forces: np.ndarray, contacts: np.ndarray) -> np.ndarray:
        """(T−1, n, 13) the state at the start of every substep of every frame, starting each frame
        from ``states`` (T, 13) under ``forces`` (T−1, K, 3) world N, contacts (K, 3) object frame."""
        n = self.config.substeps
        out = np.empty((len(forces), n, 13))
        for t in range(len(forces)):
            s = states[t]
            for k in range(n):
                out[t, k] = s
                s = np.asarray(self._substep(s, np.ravel(forces[t]), np.ravel(contacts), *self._params), float).ravel()
        return out

    def linearise(self, state: np.ndarray, forces: np.ndarray, contacts: np.ndarray) -> FrameLinearisation:
        """The step and its exact Jacobians (see :class:`FrameLinearisation`)."""
        nxt, ds, df, dc = self._jac(state, np.ravel(forces), np.ravel(contacts), *self._params)
        return FrameLinearisation(np.asarray(nxt, float).ravel(), np.asarray(ds, float),
                                  np.asarray(df, float), np.asarray(dc, float))
