"""The constants of Bullet's free-body integrator that every replica shares (the torch and CasADi
backends read them here), copied from Bullet so rounding matches (DESIGN.md §4): its quaternion
update's small-angle switch and Taylor coefficient, its per-substep angular-motion limit, and
btMultiBody's ±100 velocity clamp (:data:`forceopt.sim.base.VELOCITY_CLAMP`, re-exported).
"""

from __future__ import annotations

import math

from forceopt.sim.base import VELOCITY_CLAMP

# Bullet's small-angle switch of the quaternion update (|ω| below it: Taylor expansion) and its
# Taylor coefficient (≈ 1/48), as Bullet writes them.
SMALL_ANGLE = 0.001
TAYLOR_C = 0.020833333333
# Bullet's ANGULAR_MOTION_THRESHOLD (½·SIMD_HALF_PI = π/4): btMultiBody::integrateTransforms sets
# |ω| to π/(4·dt) in the half-angle formula when |ω|·dt exceeds it (ω itself is kept, so dq is not unit
# and the normalisation after the product sets the turn). Measured: replicated, PyBullet agrees to 1e-16.
ANGULAR_LIMIT = 0.5 * (0.5 * math.pi)

__all__ = ["ANGULAR_LIMIT", "SMALL_ANGLE", "TAYLOR_C", "VELOCITY_CLAMP"]
