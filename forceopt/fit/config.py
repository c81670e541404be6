"""What one fit runs with: the solver, the dynamics model, the prior that splits the net wrench, and
the weights of every cost term.

Units of the cost (``0.5·Σ r²``): the reprojection residuals are pixels at 1920×1080, so every prior
weight the solvers see is in px² per (unit of the prior's residual)². By default the weights are
data-driven: dimensionless λ (``lambda_smooth``, ``lambda_magnitude``) converted per sequence with its
noise and weight (:mod:`forceopt.fit.scales`), so one λ means the same on every object and noise level.
An explicit ``w_magnitude`` / ``w_smooth`` (px²/N²) is used as given; :func:`legacy_weights` is the
former fixed px²/N² table, only for a caller that asks for it. The defaults were chosen on the fit
benchmark (results/README.md; the measurements: docs/notes.md, "Fit (issue 21)").

A :class:`Prior` names which prior decided the split between fingers; it sets which weights are on.
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from forceopt.configflags import setting
from forceopt.conventions import FORCE_FRAMES
from forceopt.errors import ForceoptError, check_choice, check_positive
from forceopt.fit.scales import ProblemScales

# Dimensionless prior weights (forceopt.fit.scales): inverse prior variances in units of the object's
# weight m|g| per finger and frame, chosen on the benchmark (results/README.md). λ_magnitude = 0.03 is a
# finger force of about 6 m|g|: weaker lets the squeeze (which world-frame forces let explain rotation
# noise) grow on noisy clips, stronger splits the fingers better but biases the net force.
LAMBDA_SMOOTH = 2000.0
LAMBDA_MAGNITUDE = 0.03
ROBUST_SIGMAS = 3.0  # the robust loss turns linear beyond this many σ̂ of keypoint error
ROBUST_MIN_PX = 5.0  # ... but never below 5 px (noise-free data: the start is far off, keep Gauss-Newton quadratic)


class _Choice(str, enum.Enum):
    """A string enum whose ``resolve`` names the valid choices on error (theseus-style)."""

    @classmethod
    def resolve(cls, value) -> _Choice:
        if isinstance(value, cls):
            return value
        try:
            return cls(str(value).lower())
        except ValueError:
            raise ForceoptError(
                f"{cls.__name__.lower()}: unknown value {value!r}; choose one of "
                f"{', '.join(m.value for m in cls)}"
            ) from None


class Prior(_Choice):
    """Which prior decides the split of the net wrench between fingers.

    MINNORM: minimum total squared force (magnitude prior only).
    SMOOTH: temporal smoothness, plus a weak magnitude prior (smoothness alone leaves a constant
        internal squeeze undetermined).
    MINNORM_SMOOTH: both.
    """

    MINNORM = "minnorm"
    SMOOTH = "smooth"
    MINNORM_SMOOTH = "minnorm+smooth"


class Solver(_Choice):
    SCIPY = "scipy"
    CASADI = "casadi"


class SimModel(_Choice):
    """The frame model, named as its :func:`forceopt.sim.make_simulator` backend.

    CASADI: the exact integrator written in CasADi symbols (exact Jacobians).
    PYBULLET: PyBullet rollouts with the paper's central-difference Jacobians (FD-PyBullet).
    The former name "replica" still resolves to CASADI (results written before the rename say it).
    """

    CASADI = "casadi"
    PYBULLET = "pybullet"

    @classmethod
    def _missing_(cls, value):
        return cls.CASADI if value == "replica" else None


class ConeMode(_Choice):
    """How least_squares keeps the fingers in their friction cones (IPOPT always uses constraints):
    PENALTY (exterior penalty, default), SMOOTH (smooth map onto the open cone), PYRAMID (inscribed
    pyramid, weights ≥ 0 as bounds). See :mod:`forceopt.fit.cone`."""

    PENALTY = "penalty"
    SMOOTH = "smooth"
    PYRAMID = "pyramid"


class RobustLoss(_Choice):
    SOFT_L1 = "soft_l1"
    HUBER = "huber"
    CAUCHY = "cauchy"
    L2 = "l2"


class LambdaRule(_Choice):
    """How the smoothness weight is chosen: EVIDENCE (marginal likelihood, per sequence) or FIXED."""

    EVIDENCE = "evidence"
    FIXED = "fixed"


@dataclass(frozen=True)
class FitConfig:
    """Resolved configuration of one per-sequence fit (saved next to every output). Why each default
    is what it is: results/README.md and docs/notes.md, "Fit (issue 21)".

    Attributes:
        solver: "scipy" (least_squares; default, the only one of ``forceopt fit``) or "casadi" (IPOPT,
            cone as constraints): an expert option that needs explicit prior weights and skips the
            refinement (results/fit_entry_points.md).
        sim: frame model, "casadi" (exact model and derivatives; default) or "pybullet" (FD-PyBullet,
            the paper's central differences; the same stages, slower per solve).
        prior: which prior splits the net wrench (:class:`Prior`; default "smooth").
        mu: friction coefficient of every finger (≥ 0; default 0.8).
        fit_contacts: also fit the contact points (tangent offsets, re-projected onto the surface); the
            refinement then holds them where the contact solve left them. Default off.
        fit_velocity: also fit the initial velocity (v0, ω0). Default off: with free per-frame forces
            v0 is not observable from the keypoints (tests/fit/test_observability.py).
        robust_loss: per-keypoint robust loss of the reprojection error (default "soft_l1").
        robust_scale_px: px, its scale; None (default) → max(ROBUST_SIGMAS·σ̂, ROBUST_MIN_PX).
        w_magnitude, w_smooth: px²/N², explicit weights of the minimum-norm and smoothness priors;
            None (default) → from ``lambda_magnitude`` / ``lambda_smooth`` and the sequence's scales.
        lambda_smooth, lambda_magnitude: dimensionless prior weights (:mod:`forceopt.fit.scales`;
            defaults LAMBDA_SMOOTH, LAMBDA_MAGNITUDE); with ``lambda_rule="evidence"``
            ``lambda_smooth`` only seeds the first solve.
        noise_px: px per coordinate, the annotation noise σ; None (default) → estimated per sequence.
        w_contact: px²/m², weight keeping fitted contacts near their initial value (default 1e3).
        w_cone: px²/N², weight of the exterior cone penalty (scipy, cone="penalty"; default 1e3: stiff
            enough that violations stay small, soft enough for least_squares).
        cone_width: smoothing width of the cone penalty's kink (default 0: exact).
        cone_anchor: in the cone stage, the minimum-norm prior pulls towards the re-split (the split
            nearest to the fit's inside the cones with its frame-start wrench) instead of towards zero:
            inside the cones friction takes normal force in proportion, so a pull towards zero also
            shrinks the net force. Default on.
        cone: least_squares' cone handling (:class:`ConeMode`; default "penalty").
        smooth_frame: the frame the smoothness prior compares a finger's forces in, "world" (default)
            or "body" (the object frame at each frame's start; :mod:`forceopt.fit.costs.smoothness`).
        pyramid_sides: sides of the inscribed friction pyramid (scipy, cone="pyramid"; default 8).
        warm_start: before the full solve, fit the forces frame after frame through the simulator: the
            full single-shooting problem is strongly nonlinear in the torque, and this puts it in its
            basin. Default on.
        warm_window: frames each warm-start problem looks ahead (fitted together, the first kept; default
            3): one frame alone cannot tell a depth force from its velocity consequences.
        w_warm_smooth: px²/N², pull of each warm-start frame's forces towards the previous frame's,
            damping the acceleration noise ∝ σ/Δt² one frame alone makes of annotation noise (default 0).
        max_iter: solver iteration cap (default 50).
        warm_max_iter: iteration cap of each warm-start window; None (default) → ``max_iter``. Small
            caps suit noisy batch pseudo-labelling (results/README.md).
        tol: relative tolerance on the cost (scipy ftol/xtol, IPOPT tol; default 1e-8).
        refine: after the full solve, the refinement (:mod:`forceopt.fit.stages.refine`: Cauchy loss,
            outliers judged against the fitted trajectory, the smoothness weight re-chosen per
            ``lambda_rule``) and the cone stage. scipy only; default on.
        rescue: refit a fit whose residual RMS exceeds the verdict's bound without the annotations
            their keypoint tracks reject, kept when its residual is lower
            (:mod:`forceopt.fit.stages.rescue`). Default on.
        lambda_rule: "evidence" (default: the smoothness weight maximising the marginal likelihood per
            sequence, :mod:`forceopt.fit.evidence`) or "fixed" (``lambda_smooth`` as given).
        clean_steps: on annotations better than the prior weights' σ floor (noise-free data), the
            refinement cuts both prior weights by 100× up to this many times (default 4; 0: off), since
            the floored weights bias fast-changing forces (results/fit_short_clips.md). Only with the
            data-driven weights.
        fd_force_step, fd_state_step, fd_contact_step: the paper's central-difference steps (N, state
            units, m) for the FD-PyBullet model.
    """

    # the flags `forceopt fit --help` shows first (every field has one: --help-all)
    CLI_FIRST: ClassVar[tuple[str, ...]] = ("sim", "prior", "mu", "fit_contacts", "fit_velocity", "noise_px",
                                            "lambda_rule", "lambda_smooth", "refine", "rescue", "max_iter")

    solver: str = setting("scipy", choices=Solver)
    sim: str = setting("casadi", choices=SimModel)
    prior: str = setting("smooth", choices=Prior)
    mu: float = 0.8
    fit_contacts: bool = False
    fit_velocity: bool = False
    robust_loss: str = setting("soft_l1", choices=RobustLoss)
    robust_scale_px: float | None = None
    w_magnitude: float | None = None
    w_smooth: float | None = None
    lambda_smooth: float = LAMBDA_SMOOTH
    lambda_magnitude: float = LAMBDA_MAGNITUDE
    noise_px: float | None = None
    w_contact: float = 1e3
    w_cone: float = 1e3
    cone_width: float = 0.0
    cone_anchor: bool = True
    cone: str = setting("penalty", choices=ConeMode)
    smooth_frame: str = setting("world", choices=FORCE_FRAMES)
    pyramid_sides: int = 8
    warm_start: bool = True
    warm_window: int = 3
    w_warm_smooth: float = 0.0
    max_iter: int = 50
    warm_max_iter: int | None = None
    tol: float = 1e-8
    refine: bool = True
    rescue: bool = True
    lambda_rule: str = setting("evidence", choices=LambdaRule)
    clean_steps: int = 4
    fd_force_step: float = 0.01
    fd_state_step: float = 0.01
    fd_contact_step: float = 0.05

    def __post_init__(self):
        # Normalise the string choices (raises on unknown names, listing the valid ones).
        object.__setattr__(self, "solver", Solver.resolve(self.solver).value)
        object.__setattr__(self, "sim", SimModel.resolve(self.sim).value)
        object.__setattr__(self, "prior", Prior.resolve(self.prior).value)
        object.__setattr__(self, "robust_loss", RobustLoss.resolve(self.robust_loss).value)
        object.__setattr__(self, "cone", ConeMode.resolve(self.cone).value)
        object.__setattr__(self, "lambda_rule", LambdaRule.resolve(self.lambda_rule).value)
        if not (self.mu >= 0 and np.isfinite(self.mu)):
            raise ForceoptError(f"mu: must be a finite number >= 0, got {self.mu}")
        if self.robust_scale_px is not None:
            check_positive("robust_scale_px", self.robust_scale_px)
        if self.noise_px is not None:
            check_positive("noise_px", self.noise_px)
        for name in ("lambda_smooth", "lambda_magnitude"):
            if not (getattr(self, name) >= 0 and np.isfinite(getattr(self, name))):
                raise ForceoptError(f"{name}: must be a finite number >= 0, got {getattr(self, name)}")
        for name in ("w_magnitude", "w_smooth"):
            w = getattr(self, name)
            if w is not None and not (w >= 0 and np.isfinite(w)):
                raise ForceoptError(f"{name}: must be a finite number >= 0, got {w}")
        for name in ("w_contact", "w_cone", "w_warm_smooth"):
            if not (getattr(self, name) >= 0 and np.isfinite(getattr(self, name))):
                raise ForceoptError(f"{name}: must be a finite number >= 0, got {getattr(self, name)}")
        check_choice("smooth_frame", self.smooth_frame, FORCE_FRAMES)
        if int(self.pyramid_sides) < 3:
            raise ForceoptError(f"pyramid_sides: must be >= 3, got {self.pyramid_sides}")
        if int(self.warm_window) < 1:
            raise ForceoptError(f"warm_window: must be >= 1, got {self.warm_window}")
        if int(self.clean_steps) < 0:
            raise ForceoptError(f"clean_steps: must be >= 0, got {self.clean_steps}")
        if int(self.max_iter) < 1:
            raise ForceoptError(f"max_iter: must be >= 1, got {self.max_iter}")
        if self.warm_max_iter is not None and int(self.warm_max_iter) < 1:
            raise ForceoptError(f"warm_max_iter: must be >= 1, got {self.warm_max_iter}")
        if Solver(self.solver) is Solver.CASADI and (self.w_magnitude is None or
                                                      (Prior(self.prior) is not Prior.MINNORM and self.w_smooth is None)):
            # At the data-driven weights (tiny on clean data) IPOPT stops at its iteration cap far from
            # least_squares' answer: refuse rather than return that with exit 0.
            raise ForceoptError("solver casadi: needs explicit prior weights (w_magnitude, and w_smooth for "
                                "a smooth prior; e.g. prior='minnorm', w_magnitude=1e-5); at the data-driven "
                                "defaults it does not match the scipy solver, which is the default")
        check_positive("tol", self.tol)
        for name in ("fd_force_step", "fd_state_step", "fd_contact_step"):
            check_positive(name, getattr(self, name))

    def weights(self, scales: ProblemScales) -> tuple[float, float]:
        """(w_magnitude, w_smooth) in the solvers' px²/N².

        An explicit ``w_magnitude`` / ``w_smooth`` is used as given. Otherwise the prior's
        dimensionless weights λ are converted with the sequence's scales, ``w = λ·σ̂²/(m|g|)²``
        (:mod:`forceopt.fit.scales`). The former fixed px²/N² table is :func:`legacy_weights`, which a
        caller passes as explicit weights."""
        if scales is None:
            raise ForceoptError("FitConfig.weights: needs the sequence's scales (forceopt.fit.scales); the "
                                "former fixed px²/N² weights are forceopt.fit.config.legacy_weights(prior)")
        prior = Prior(self.prior)
        on = {Prior.MINNORM: (True, False), Prior.SMOOTH: (True, True), Prior.MINNORM_SMOOTH: (True, True)}[prior]
        default = (scales.weight_px2_per_N2(self.lambda_magnitude) if on[0] else 0.0,
                   scales.weight_px2_per_N2(self.lambda_smooth) if on[1] else 0.0)
        wm = default[0] if self.w_magnitude is None else float(self.w_magnitude)
        ws = default[1] if self.w_smooth is None else float(self.w_smooth)
        if wm == 0.0:
            raise ForceoptError("w_magnitude: must be > 0 (without it the internal squeeze is undetermined)")
        return wm, ws

    def robust_scale(self, sigma_px: float) -> float:
        """px: the robust loss's scale, ``robust_scale_px`` or max(ROBUST_SIGMAS·σ̂, ROBUST_MIN_PX)."""
        if self.robust_scale_px is not None:
            return float(self.robust_scale_px)
        return max(ROBUST_SIGMAS * float(sigma_px), ROBUST_MIN_PX)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> FitConfig:
        """Inverse of :meth:`to_dict`; unknown keys are an error (they are usually typos)."""
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ForceoptError(f"fit config: unknown keys {sorted(unknown)}")
        return cls(**d)


# The former fixed px²/N² prior weights for least_squares, from before the data-driven scaling of
# forceopt.fit.scales; the fit benchmark's named-prior rows (the older rows of results/README.md) ask for
# them by name. Nothing uses them unless it calls legacy_weights.
LEGACY_WEIGHTS = {Prior.MINNORM: (1e-8, 0.0), Prior.SMOOTH: (1e-7, 1e-6), Prior.MINNORM_SMOOTH: (1e-8, 1e-6)}


def legacy_weights(prior: str) -> tuple[float, float]:
    """(w_magnitude, w_smooth) px²/N²: the former fixed weights of ``prior`` (LEGACY_WEIGHTS), to pass
    to :class:`FitConfig` as explicit weights."""
    return LEGACY_WEIGHTS[Prior.resolve(prior)]
