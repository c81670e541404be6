"""The problem's own scales, so that one prior weight means the same on every object and noise level.

The objective is written dimensionless (:mod:`forceopt.fit.config`):

    Σ_coords (e / σ)²  +  λ_smooth · Σ (ΔF_tk / (m|g|))²  +  λ_magnitude · Σ (F_tk / (m|g|))²

with e the keypoint residual (px per coordinate), σ the sequence's annotation noise (px per
coordinate), ΔF a finger's force change between consecutive video frames (time in frames) and m|g|
the object's weight. In those units λ is the inverse variance of the prior: λ_smooth = 2000 says a
finger's force changes by about 0.02 m|g| per frame. The solvers keep seeing a cost in px² — the
same problem multiplied by σ² — so the weights handed to them are ``w = λ·σ²/(m|g|)²`` px²/N².

σ comes from the data, per sequence (:func:`estimate_noise_px`): the per-frame PnP fits of the
initialisation leave residuals whose spread, corrected for the 6 pose parameters each frame fits, is
the annotation noise; a median absolute deviation keeps outliers out. On noise-free data σ̂ drops to
``SIGMA_FLOOR_PX``, so every prior weight becomes tiny and the fit exact; on noisy data the prior
scales with the noise without any flag. A clip that carries no redundancy at all (no frame with 4
points, no keypoint tracked over 4 frames: e.g. ≤ 2 points per frame) cannot tell noise from motion;
its σ̂ is then *assumed* (``SIGMA_ASSUMED_PX``), not floored: taken for noise-free, such a clip's
prior would be far too weak for noisy annotations (docs/notes.md, "Fit (issue 21)").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from forceopt.geometry.projection import state_to_keypoints_px

SIGMA_PRIOR_MIN_PX = 0.5  # px: the σ the prior weights are scaled with never drops below this
SIGMA_FLOOR_PX = 1e-3  # px: below this the annotations are as good as exact (and PnP's residual is solver noise)
MIN_POINTS = 4  # 2n − 6 ≥ 2 residual degrees of freedom per frame
MAD_TO_SIGMA = 1.482602218505602  # σ of a normal distribution per unit of median absolute deviation
MIN_RESIDUALS = 8  # fewer coordinate residuals say nothing about σ
OUTLIER_SIGMAS = 4.0  # a point error beyond this many σ (2D norm) is an outlier
TRIM_SIGMAS = 8.0  # stage 1's cut, in units of the robust pose's MAD scale, which runs low (the pose leans
# towards points): at 4 it trimmed good points and σ̂ came out 20–35 % low at 3 px
OUTLIER_MIN_PX = 3.0  # ... and beyond 3 px in any case (noise-free data: σ̂ is at its floor)
SIGMA_ASSUMED_PX = 3.0  # px: σ taken when the data cannot say (hand-clicked 1920×1080 annotations: 2–5 px)


@dataclass(frozen=True)
class NoiseEstimate:
    """σ̂ of the annotations, px per coordinate at 1920×1080.

    Attributes:
        sigma_px: the estimate, ≥ SIGMA_FLOOR_PX (the floor when the data carries no measurable noise;
            ``SIGMA_ASSUMED_PX`` when too few points say anything, see ``estimated``).
        at_floor: σ̂ is the floor (the annotations carry no measurable noise).
        n_residuals: coordinate residuals the estimate rests on.
        estimated: False when the data could not say and σ̂ is ``SIGMA_ASSUMED_PX``.
    """

    sigma_px: float
    at_floor: bool
    n_residuals: int
    outliers: np.ndarray | None = None  # (T, N) bool: annotations set aside (see estimate_noise_px)
    estimated: bool = True

    @property
    def n_outliers(self) -> int:
        return 0 if self.outliers is None else int(self.outliers.sum())


@dataclass(frozen=True)
class ProblemScales:
    """sigma: the noise estimate; force_N: m|g|, N."""

    noise: NoiseEstimate
    force_N: float

    def weight_px2_per_N2(self, lam: float) -> float:
        """A dimensionless prior weight λ in the solvers' px²/N² (module docstring), with σ at least
        SIGMA_PRIOR_MIN_PX: on noise-free data a frame with 2 visible points leaves directions only the
        prior decides, and at σ̂'s floor its curvature is too small for the solver to settle them."""
        sigma = max(self.noise.sigma_px, SIGMA_PRIOR_MIN_PX)
        return float(lam) * sigma ** 2 / self.force_N ** 2


def estimate_noise_px(observed_px: np.ndarray, visible: np.ndarray, poses: np.ndarray, solved: np.ndarray,
                      points_obj: np.ndarray, camera) -> NoiseEstimate:
    """σ̂ from per-frame pose fits (module docstring).

    Args:
        observed_px: (T, N, 2) annotations, px (NaN where invisible).
        visible: (T, N) bool.
        poses: (T, 7) each frame's own robust PnP pose [p, q xyzw] (the initialisation's).
        solved: (T,) bool, frames whose pose is their own (frame 0's pose is given, not fitted).
        points_obj: (N, 3) keypoints, object frame, m; camera: the sequence's camera.

    Two stages, because a robust (soft-L1) pose leaves residuals whose spread underestimates σ (it
    leans towards some points) while a plain least-squares pose is pulled by
    outliers: (1) at the robust pose, points beyond ``TRIM_SIGMAS`` × the pooled MAD scale are
    outliers; (2) every usable frame (solved, ≥ MIN_POINTS inliers) is refitted by plain least squares
    on its inliers, and σ̂² = Σ e² / Σ (2n − 6), the unbiased residual variance of a 6-parameter fit.
    Finally every annotation of a usable frame farther than max(OUTLIER_SIGMAS·√2·σ̂, OUTLIER_MIN_PX)
    from its frame's robust pose is marked an outlier (``outliers``): the fit sets them aside. With a
    tiny noise (the prior then fades) a single 40 px click would otherwise move its frame's pose by a
    pixel, i.e. the force by ~σ/Δt².
    """
    from forceopt.geometry.pnp import PnPConfig, keypoints_px_to_pose

    states = np.zeros((poses.shape[0], 13))
    states[:, :7] = poses
    projected = np.asarray(state_to_keypoints_px(states, points_obj, camera), float)
    e_all = np.where(visible[..., None], projected - observed_px, np.nan)
    usable = solved & (visible.sum(axis=1) >= MIN_POINTS) & np.isfinite(poses).all(axis=1)
    pooled = e_all[usable][visible[usable]].ravel()
    if pooled.size < MIN_RESIDUALS:
        return _from_tracks(observed_px, visible)
    mad_sigma = MAD_TO_SIGMA * float(np.median(np.abs(pooled)))
    if not mad_sigma > SIGMA_FLOOR_PX:
        return NoiseEstimate(SIGMA_FLOOR_PX, True, int(pooled.size),
                             _outliers(observed_px, visible, poses, usable, points_obj, camera, SIGMA_FLOOR_PX))
    linear = PnPConfig(loss="linear")
    ss, dof = 0.0, 0
    for t in np.flatnonzero(usable):
        inlier = visible[t] & (np.linalg.norm(np.nan_to_num(e_all[t]), axis=-1) <= TRIM_SIGMAS * mad_sigma)
        n = int(inlier.sum())
        if n < MIN_POINTS:
            continue
        fit = keypoints_px_to_pose(observed_px[t], inlier, points_obj, camera,
                                   init=(poses[t, :3], poses[t, 3:7]), config=linear)
        ss += fit.rms_px ** 2 * 2 * n  # rms_px is per coordinate
        dof += 2 * n - 6
    sigma = mad_sigma if dof == 0 else float(np.sqrt(ss / dof))
    sigma = max(sigma, SIGMA_FLOOR_PX)
    return NoiseEstimate(sigma, not sigma > SIGMA_FLOOR_PX, int(pooled.size),
                         _outliers(observed_px, visible, poses, usable, points_obj, camera, sigma))


def _outliers(observed_px, visible, poses, usable, points_obj, camera, sigma: float) -> np.ndarray:
    """(T, N) bool: per usable frame, the worst annotation is set aside while it lies farther than the
    threshold from the least-squares pose of the points still kept (re-fitted after each removal), as
    long as ≥ MIN_POINTS + 1 points remain to judge by: one far click pulls a pose fitted to all points,
    so judging every point at that pose would also discard good ones."""
    from forceopt.geometry.pnp import PnPConfig, keypoints_px_to_pose

    thr = max(OUTLIER_SIGMAS * np.sqrt(2.0) * sigma, OUTLIER_MIN_PX)
    linear = PnPConfig(loss="linear")
    out = np.zeros(visible.shape, dtype=bool)
    for t in np.flatnonzero(usable):
        keep = visible[t].copy()
        pose = (poses[t, :3], poses[t, 3:7])
        while keep.sum() > MIN_POINTS:
            fit = keypoints_px_to_pose(observed_px[t], keep, points_obj, camera, init=pose, config=linear)
            pose = (fit.p, fit.q)
            st = np.zeros((1, 13))
            st[0, :3], st[0, 3:7] = fit.p, fit.q
            err = np.linalg.norm(np.asarray(state_to_keypoints_px(st, points_obj, camera), float)[0] - observed_px[t],
                                 axis=-1)
            err = np.where(keep, err, -1.0)
            worst = int(np.argmax(err))
            if err[worst] <= thr:
                break
            keep[worst] = False
            out[t, worst] = True
    return out


TRACK_MIN_PX = 10.0  # px: well above what a track's interpolation misses by on noise-free data
TRACK_MAX_WEIGHT = 1.0  # interpolation weights above 1 carry a neighbour's error into the point judged


def track_outliers(observed_px: np.ndarray, visible: np.ndarray, sigma: float) -> np.ndarray:
    """(T, N) bool: annotations their own keypoint's track rejects, for frames a pose cannot judge.

    The per-frame test (:func:`estimate_noise_px`) needs MIN_POINTS + 1 points to judge one, so a click
    in a frame with 3–4 points is never judged there. Across frames, each keypoint's image track is
    smooth: an annotation is predicted from its track's nearest visible neighbours (:func:`_track_misses`)
    and judged by the miss over its noise gain against max(OUTLIER_SIGMAS·√2·σ, TRACK_MIN_PX). One bad
    click also spoils its neighbours' predictions, so in the worst track the annotation set aside is
    the one whose removal leaves the track's largest miss smallest (a track left with < 3 points, which
    nothing judges, last; ties: the largest miss), and the track is judged again. It also takes a few
    good points (docs/notes.md), which is why only the rescue runs it.

    Args:
        observed_px: (T, N, 2) annotations, px; visible: (T, N) bool, those to judge and judge by;
        sigma: σ̂, px per coordinate.
    """
    thr = max(OUTLIER_SIGMAS * np.sqrt(2.0) * sigma, TRACK_MIN_PX)
    keep = np.asarray(visible, bool).copy()
    out = np.zeros_like(keep)
    z = np.stack([_track_misses(observed_px[:, k], keep[:, k]) for k in range(keep.shape[1])], axis=1)
    while (z > thr).any():
        k = int(np.argmax(z.max(axis=0)))
        best = None
        for t in np.flatnonzero(z[:, k] > thr):
            without = keep[:, k].copy()
            without[t] = False
            left = _track_misses(observed_px[:, k], without)
            # a removal that leaves < 3 points leaves nothing judged, not a clean track
            rank = (int(without.sum()) < 3, float(left.max()), -float(z[t, k]))
            if best is None or rank < best[0]:
                best = (rank, t, left)
        _, t, z[:, k] = best
        keep[t, k], out[t, k] = False, True
    return out


def _track_misses(track_px: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """(T,): each visible annotation of one track (T, 2) against its prediction, over the noise gain
    √(1 + Σw²) of the prediction's weights w, px; 0 where it cannot be predicted (< 3 visible).

    Inside the track: Lagrange interpolation through ≤ 2 nearest visible neighbours on each side, the
    farthest dropped until every |w| ≤ TRACK_MAX_WEIGHT (down to linear interpolation), so that one bad
    neighbour is not amplified into a good point. The two ends: linear extrapolation from their two
    nearest neighbours (weights 2 and −1 for consecutive frames: the removal rule of track_outliers
    decides between an end and its neighbour)."""
    z = np.zeros(visible.shape)
    ts = np.flatnonzero(visible)
    if ts.size < 3:
        return z
    stencils = [(ts[0], ts[1:3]), (ts[-1], ts[-3:-1])]
    for i in range(1, ts.size - 1):
        t = ts[i]
        nb = np.concatenate([ts[max(0, i - 2):i], ts[i + 1:i + 3]])
        while nb.size > 2 and np.abs(_lagrange(nb, t)).max() > TRACK_MAX_WEIGHT:
            left, right = nb < t, nb > t  # drop the farthest neighbour, never a side's last one
            droppable = (left & (left.sum() > 1)) | (right & (right.sum() > 1))
            nb = np.delete(nb, int(np.argmax(np.where(droppable, np.abs(nb - t), -1))))
        stencils.append((t, nb))
    for t, nb in stencils:
        w = _lagrange(nb, t)
        z[t] = np.linalg.norm(w @ track_px[nb] - track_px[t]) / np.sqrt(1.0 + float(w @ w))
    return z


def _lagrange(nodes: np.ndarray, t: float) -> np.ndarray:
    """The Lagrange weights of ``nodes`` (frame indices) at ``t``: the polynomial through them at t."""
    return np.array([np.prod([(t - b) / (a - b) for b in nodes if b != a]) for a in nodes])


def _from_tracks(observed_px: np.ndarray, visible: np.ndarray) -> NoiseEstimate:
    """Fallback when no frame has enough points for a pose fit: third differences of each keypoint's
    track over 4 consecutive visible frames, Δ³x = x₃ − 3x₂ + 3x₁ − x₀, whose noise part has variance
    20σ² while a hand's smooth motion contributes little (an upper bound otherwise), MAD-scaled."""
    v = visible[3:] & visible[2:-1] & visible[1:-2] & visible[:-3]
    x = observed_px
    d3 = (x[3:] - 3 * x[2:-1] + 3 * x[1:-2] - x[:-3])[v].ravel()
    if d3.size < MIN_RESIDUALS:
        return NoiseEstimate(SIGMA_ASSUMED_PX, False, int(d3.size), estimated=False)
    sigma = MAD_TO_SIGMA * float(np.median(np.abs(d3))) / np.sqrt(20.0)
    return NoiseEstimate(max(sigma, SIGMA_FLOOR_PX), not sigma > SIGMA_FLOOR_PX, int(d3.size))
