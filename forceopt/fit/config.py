"""What one fit runs with: the solver, the dynamics model, the prior that splits the net wrench, and
the weights of every cost term.

Units of the cost (``0.5·Σ r²``): the reprojection residuals are pixels at 1920×1080, so every prior
weight is in px² per (unit of the prior's residual)². Defaults and why:

- ``robust_scale_px = 5``: soft-L1 on each keypoint's 2D error; quadratic below ~5 px (3 px Gaussian
  annotation noise per coordinate has an error norm of ~4.2 px), linear above (outliers, bad frames).
- ``w_magnitude = 1e-8`` px²/N² (minimum-norm prior on every finger force). It must choose the split
  inside the grasp map's null space (DESIGN.md §7) without biasing the observable net wrench. The
  data term is weakest for the *torque*: a held object's torque is ~1e-3 N·m, and the squeeze (set
  by the prior) adds a torque of order |F_int|·|c|·ω·Δt because the lever arms turn during a frame
  while the world-frame forces are held, so the motion pins the net torque only up to the split
  (results/README.md, the oracle row). Any pull of the prior on the finger forces (a few N each,
  w·F per N) moves that torque until the data term balances it. Measured on 8
  clean benchmark clips (true initial state): median net-torque error 25 % at 1e-5 (5 of 8 fits
  crawling along the prior-vs-data valley to the iteration cap; 300 iterations did not help),
  2.6 % at 1e-6, 1.9 % at 1e-7, 1.1 % at 1e-8 (all converged, median net force ≤ 0.01 %, per-finger error
  unchanged: the split is the minimum-norm one at any weight); 1e-3 biased even the net force by up
  to 5 %. Gauss-Newton still resolves the split exactly (it is a quadratic direction).
- ``w_smooth = 1e-6`` px²/N² on frame-to-frame force differences (temporal-smoothness prior), for
  the same reason: on the same clips the median net-torque error was 3.3 % at 1e-4 (4 of 8 at the
  cap), 1.1 % at 1e-6 (with the SMOOTH prior's w_magnitude = 1e-7; 1e-9 there left one clip's
  squeeze loose, 87 %). On all 30 clean benchmark clips: results/README.md.
  Noisy annotations need far more (``w_smooth`` ~10: results/README.md).
  These are least_squares' defaults. IPOPT (``solver="casadi"``) keeps 1e-5 (minnorm) and 1e-4
  (smooth): on a test clip it stopped at its iteration cap at 1e-7 (50 iterations) and 1e-8 (200),
  4–5 % off in torque and its forces ~100 % from least_squares'; it needs that curvature.
- ``w_cone = 1e3`` px²/N² (exterior cone penalty): stiff enough that violations stay ~1e-5 N, soft
  enough for least_squares (1e6 made it crawl: measured 57 % net-force error at the iteration cap).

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
# weight m|g| per finger and frame; measured on the benchmark (results/README.md). λ_magnitude = 0.03 is
# a finger force of about 6 m|g|: at 1e-3 (about 30 m|g|) the squeeze, which the world-frame hold lets
# explain rotation noise, grew on noisy clips to 6.4× the true largest finger force (58 N on a 0.57 kg
# airplane). Measured on the 8 stand-in clips at 0 / 3 / 5 px (median net force; largest finger force ÷
# true): 1e-3: 0.10 / 2.2 / 2.8 %, 6.4×; 0.01: 0.12 / 2.3 / 2.8 %, 2.2×; 0.03: 0.15 / 2.6 / 2.3 %, 1.4×;
# 0.1: 0.17 / 3.2 / 2.6 %, 1.1× — stronger splits the fingers better but biases the net force.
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
    SMOOTH: temporal smoothness, plus a weak magnitude prior (w_magnitude = 1e-7; smoothness alone
        leaves a constant internal squeeze undetermined, and 1e-9 measured too weak to fix it).
    MINNORM_SMOOTH: both at their default weights.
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
    """Resolved configuration of one per-sequence fit (saved next to every output).

    Attributes:
        solver: "scipy" (least_squares; the default estimator and the only one of ``forceopt fit``) or
            "casadi" (IPOPT, cone as constraints): an expert option, not the default estimator — it needs
            explicit prior weights, skips the refinement stage, and at the default objective does not
            reach least_squares' error (results/fit_entry_points.md).
        sim: "casadi" (the exact model, exact derivatives) or "pybullet" (FD-PyBullet, the paper's way;
            the same stages, refinement included, with central-difference Jacobians: slower per solve).
        prior: which prior splits the net wrench (see :class:`Prior`).
        mu: friction coefficient of every finger (≥ 0).
        fit_contacts: also fit the contact points (tangent offsets, re-projected onto the surface); the
            refinement then runs with the contacts held at those the contact solve found.
        fit_velocity: also fit the initial velocity (v0, ω0).
        robust_loss: per-keypoint robust loss of the reprojection error.
        robust_scale_px: px, scale of the robust loss.
        w_magnitude: px²/N², weight of the minimum-norm prior; None → the prior's default.
        w_smooth: px²/N², weight of the smoothness prior; None → the prior's default.
        lambda_smooth: dimensionless smoothness weight: inverse variance of a finger's force change per
            frame in units of the object's weight m|g| (with ``lambda_rule="evidence"`` it seeds the choice).
        lambda_magnitude: dimensionless minimum-norm weight, in units of the object's weight.
        noise_px: annotation noise σ, px per coordinate; None → estimated per sequence.
        w_contact: px²/m², weight keeping fitted contacts near their initial value.
        w_cone: px²/N², weight of the exterior cone penalty (scipy, cone="penalty").
        cone: least_squares' cone handling (see :class:`ConeMode`).
        cone_width: N, smoothing width of the cone penalty's hinge (0: a sharp hinge).
        smooth_frame: the frame the smoothness prior compares a finger's forces in: "world" (default)
            or "body" (the object frame at each frame's start; measured worse on the benchmark:
            :mod:`forceopt.fit.costs.smoothness`).
        pyramid_sides: sides of the inscribed friction pyramid (scipy, cone="pyramid").
        warm_start: before the full solve, fit each frame's forces alone, frame after frame, through
            the simulator (a one-frame problem each); the full single-shooting problem is strongly
            nonlinear in the torque (rotations accumulate), and this puts it in its basin.
        warm_window: frames each warm-start problem looks ahead (their forces are fitted together,
            only the first is kept): one frame alone cannot tell a depth force from its velocity
            consequences, which show only later.
        w_warm_smooth: px²/N², pull of each warm-start frame's forces towards the previous frame's:
            one frame alone turns annotation noise into acceleration noise ∝ σ/Δt², which the chain
            of frames amplifies; this damps it (the full solve then uses only the configured prior).
        max_iter: solver iteration cap.
        warm_max_iter: iteration cap of each warm-start window (None → ``max_iter``). The windows only
            start the full solve. On noisy annotations a cap of 5 with ``max_iter`` 15 beat 50/50 on
            every error of the 30 benchmark clips (late iterations fit the noise) in a quarter of the
            time: the batch pseudo-labelling setting (results/README.md). Clean data wants the
            defaults.
        tol: relative tolerance on the cost (scipy ftol/xtol, IPOPT tol).
        refine: after the full solve, the refinement stage of :mod:`forceopt.fit.pipeline` (Cauchy loss,
            outliers judged against the fitted trajectory, and — with ``lambda_rule="evidence"`` — the
            smoothness weight re-chosen by the marginal likelihood, ≤ ``REFINE_ROUNDS`` rounds). With
            solver scipy, either ``sim``, contacts given or fitted (``pipeline._refines``); IPOPT skips it.
        rescue: a fit whose residual RMS exceeds the verdict's bound (3·max(σ̂, 1 px)) is fitted again
            without the annotations their own keypoint tracks reject, and the refit kept when its residual
            is lower (``pipeline._rescue``; clicks in frames of 3–4 points that no pose can judge).
        cone_anchor: in the cone stage (the solves that move a split left outside the friction cones
            inside them), the minimum-norm prior pulls towards the re-split — the split nearest to the
            fit's inside the cones with its frame-start wrench — instead of towards zero. Inside the cones
            the fingers hold the load by friction, which takes normal force in proportion, so a pull
            towards zero also shrinks the net force (``pipeline._refine``).
        lambda_rule: "evidence" (the smoothness weight maximising the marginal likelihood per sequence,
            :mod:`forceopt.fit.evidence`; ``lambda_smooth`` then only seeds the first solve) or "fixed"
            (``lambda_smooth`` as given).
        clean_steps: on annotations better than the prior weights' σ floor (noise-free data:
            ``pipeline._clean_continuation``), after the refinement rounds both prior weights are cut by
            100× up to this many times, each solve from the last kept, kept while the keypoint cost falls
            (``pipeline._refine``); 0: off (the floored weights bias fast-changing forces: 2.3 % median
            net-force error on 24 clean demo-preset clips, results/fit_short_clips.md). Only with the
            data-driven weights (no explicit ``w_smooth``/``w_magnitude``, ``lambda_rule="evidence"``).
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
            # least_squares' answer (measured: 10–66 px off, once worse than its start): refuse rather
            # than return that with exit 0.
            raise ForceoptError("solver casadi: needs explicit prior weights (w_magnitude, and w_smooth for "
                                "a smooth prior; e.g. prior='minnorm', w_magnitude=1e-5); at the data-driven "
                                "defaults it does not match the scipy solver, which is the default")
        check_positive("tol", self.tol)
        for name in ("fd_force_step", "fd_state_step", "fd_contact_step"):
            check_positive(name, getattr(self, name))

    def weights(self, scales: ProblemScales | None = None) -> tuple[float, float]:
        """(w_magnitude, w_smooth) in the solvers' px²/N².

        An explicit ``w_magnitude`` / ``w_smooth`` is used as given. Otherwise the prior's
        dimensionless weights λ are converted with the sequence's scales, ``w = λ·σ̂²/(m|g|)²``
        (:mod:`forceopt.fit.scales`); without scales (a caller that has none), the legacy px²/N²
        defaults of the module docstring."""
        prior = Prior(self.prior)
        on = {Prior.MINNORM: (True, False), Prior.SMOOTH: (True, True), Prior.MINNORM_SMOOTH: (True, True)}[prior]
        if scales is not None:
            default = (scales.weight_px2_per_N2(self.lambda_magnitude) if on[0] else 0.0,
                       scales.weight_px2_per_N2(self.lambda_smooth) if on[1] else 0.0)
        elif Solver(self.solver) is Solver.CASADI:
            table = {Prior.MINNORM: (1e-5, 0.0), Prior.SMOOTH: (1e-7, 1e-4), Prior.MINNORM_SMOOTH: (1e-5, 1e-4)}
            default = table[prior]
        else:
            table = {Prior.MINNORM: (1e-8, 0.0), Prior.SMOOTH: (1e-7, 1e-6), Prior.MINNORM_SMOOTH: (1e-8, 1e-6)}
            default = table[prior]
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
