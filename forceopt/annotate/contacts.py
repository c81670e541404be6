"""Contact points on the mesh from 2D fingertip annotations across a clip (the paper's supplementary, eq. 1).

For each finger k independently::

    c_k = argmin_{c on the surface}  Σ_t visible[t, k] · ‖π(R_t c + p_t) − l_{t,k}‖²

with poses (R_t, p_t) object -> world (= camera) frame, π the distorted camera projection and
l_{t,k} the annotated fingertip pixel (1920×1080). By default each pixel residual goes through a
soft-L1 loss (``robust_scale_px``) because annotations have outlier clicks (one 64 px click on the demo
data moved a contact by 19 mm under plain squares); ``robust_scale_px=None`` is the paper's plain sum.

How "on the surface" is kept (documented choice):
1. **Global initialisation over the surface.** The cost is not convex in c (a ray seen from few
   viewpoints crosses the surface twice; the front and back faces both fit one view), so it is
   evaluated on ``n_samples`` area-uniform surface points (seeded) plus the mesh vertices; the best
   ``n_starts`` candidates that lie apart or face different ways each start a refinement and the lowest
   final cost wins (one start is not enough: beside an edge, a point on the wrong face can project
   closer than any sample of the right face, and refining it stays on its face). This also gives a
   sensible point from a single annotated frame.
2. **Refinement with a surface penalty.** Gauss–Newton/trust-region (scipy ``least_squares``) over c in
   3D on the reprojection residuals plus ``surface_weight · s(c)``, s the signed distance to the mesh
   (closest point from :mod:`forceopt.objects.surface`; gradient = the unit vector from the closest
   point, the face normal on the surface). Reprojection Jacobians are exact (closed form). With
   noise-free data the unconstrained optimum already lies on the surface, so the penalty is zero there
   and the true point is recovered; with noise the penalty pulls the depth onto the surface.
3. **Final projection** to the closest surface point (``surface_distance_m`` says how far it moved).

Shapes: poses (T, 7) ``[p(3) COM, q(4) XYZW]`` world frame; fingertips_px (T, 5, 2) px, NaN where not
annotated; contacts (5, 3) object frame (origin at COM), m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from forceopt.conventions import N_CONTACTS
from forceopt.errors import ForceoptError, check_finite, check_positive, check_shape
from forceopt.geometry.camera import Camera
from forceopt.geometry.rotations import unitquat_to_rotmat
from forceopt.objects.rigid import RigidObject
from forceopt.objects.surface import closest_surface_points, sample_surface


@dataclass(frozen=True)
class ContactFitConfig:
    """Settings of :func:`fingertips_px_to_contacts`.

    Attributes:
        n_samples: surface candidates for the global initialisation.
        n_starts: refinements per finger, from the best candidates that are ``start_separation`` m
            apart or face ``start_angle_deg`` apart; the lowest final cost wins.
        start_separation: m.
        start_angle_deg: degrees between the starts' surface normals.
        seed: seeds the candidate sampling.
        surface_weight: px per metre of signed distance to the surface in the penalty (1e4: 1 mm off the
            surface costs as much as 10 px of reprojection error). Measured on 30 box and 30 cylinder
            clips at 2 px noise: 1e3, 1e4 and 1e5 give the same errors (median 0.7-1.0 mm), 1e5 needs
            ~10x the iterations (a stiff penalty slows the trust region), 1e3 leaves the point further
            off the surface before the final projection.
        robust_scale_px: soft-L1 scale of the pixel residuals, px (quadratic below, ~linear above: an
            outlier click does not drag the point); None: plain least squares, the paper's eq. 1.
            The surface penalty stays quadratic either way.
        max_nfev: evaluation budget of the refinement.
    """

    n_samples: int = 4000
    n_starts: int = 4
    start_separation: float = 0.01
    start_angle_deg: float = 30.0
    seed: int = 0
    surface_weight: float = 1e4
    robust_scale_px: float | None = 5.0
    max_nfev: int = 200

    def __post_init__(self):
        if not (isinstance(self.n_samples, int) and self.n_samples > 0):
            raise ForceoptError(f"n_samples: must be a positive integer, got {self.n_samples!r}")
        if not (isinstance(self.n_starts, int) and self.n_starts > 0):
            raise ForceoptError(f"n_starts: must be a positive integer, got {self.n_starts!r}")
        check_positive("start_separation", float(self.start_separation))
        check_positive("surface_weight", float(self.surface_weight))
        if self.robust_scale_px is not None:
            check_positive("robust_scale_px", float(self.robust_scale_px))


@dataclass(frozen=True)
class ContactFit:
    """Recovered contact points.

    Attributes:
        contacts: (5, 3) object frame, m, on the surface; NaN for a finger never annotated.
        rms_px: (5,) RMS reprojection error over the finger's annotated frames, px (NaN if none).
        n_frames: (5,) int, annotated frames per finger.
        surface_distance_m: (5,) distance of the refined point to the surface before the final
            projection, m (how much the projection moved it).
        optimality: (5,) first-order optimality (max |gradient|) of the refinement, per finger.
    """

    contacts: np.ndarray
    rms_px: np.ndarray
    n_frames: np.ndarray
    surface_distance_m: np.ndarray
    optimality: np.ndarray

    @property
    def solved(self) -> np.ndarray:
        """(5,) bool: the finger had at least one annotated frame."""
        return self.n_frames > 0

    def errors_m(self, true_contacts: np.ndarray) -> np.ndarray:
        """(5,) Euclidean distance to ``true_contacts`` (5, 3) object frame, m (NaN where unsolved)."""
        check_shape("true_contacts", np.asarray(true_contacts), (N_CONTACTS, 3))
        return np.linalg.norm(self.contacts - np.asarray(true_contacts, float), axis=1)


def _world_points(R: np.ndarray, p: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(T, M, 3) world points of object points c (M, 3) under rotations R (T, 3, 3), positions p (T, 3)."""
    return np.einsum("tij,mj->tmi", R, c) + p[:, None, :]


def _project_with_jacobian(camera: Camera, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (N, 2) of camera-frame points x (N, 3), m, and the exact Jacobian d(u, v)/dx (N, 2, 3).

    The Brown–Conrady derivative is written out here because the refinement calls it ~100 times per
    clip and torch autograd through :meth:`Camera.project` cost ~5 ms a call against ~50 µs; the test
    checks it against central differences of :meth:`Camera.project`.
    """
    c = camera
    X, Y, Z = x[:, 0], x[:, 1], x[:, 2]
    a, b = X / Z, Y / Z                                       # normalised coordinates
    r2 = a * a + b * b
    radial = 1.0 + r2 * (c.k1 + r2 * (c.k2 + r2 * c.k3))
    dradial = c.k1 + r2 * (2.0 * c.k2 + 3.0 * r2 * c.k3)     # d radial / d r2
    # d(distorted) / d(a, b), 2×2 per point
    dxa = radial + 2.0 * a * a * dradial + 2.0 * c.p1 * b + 6.0 * c.p2 * a
    dxb = 2.0 * a * b * dradial + 2.0 * c.p1 * a + 2.0 * c.p2 * b
    dya = 2.0 * a * b * dradial + 2.0 * c.p1 * a + 2.0 * c.p2 * b
    dyb = radial + 2.0 * b * b * dradial + 6.0 * c.p1 * b + 2.0 * c.p2 * a
    # d(a, b) / d(X, Y, Z) = [[1/Z, 0, -a/Z], [0, 1/Z, -b/Z]]
    jac = np.empty((len(x), 2, 3))
    jac[:, 0, 0], jac[:, 0, 1], jac[:, 0, 2] = c.fx * dxa / Z, c.fx * dxb / Z, -c.fx * (dxa * a + dxb * b) / Z
    jac[:, 1, 0], jac[:, 1, 1], jac[:, 1, 2] = c.fy * dya / Z, c.fy * dyb / Z, -c.fy * (dya * a + dyb * b) / Z
    return camera.project(x), jac


def _starts(obj: RigidObject, camera: Camera, R, p, tips, vis, cfg: ContactFitConfig) -> np.ndarray:
    """(n_starts, 5, 3) distinct surface candidates per finger, best first by the (robust) pixel cost.

    A candidate is skipped when it lies within ``start_separation`` of a better one *and* faces the same
    way (normals within ``start_angle_deg``), so that the starts cover different local minima — the two
    faces beside an edge project close to each other, and a start on the wrong one stays on it.
    """
    samples = sample_surface(obj, cfg.n_samples, np.random.default_rng(cfg.seed))
    cand = np.concatenate([samples.points, np.asarray(obj.mesh.vertices, float)])
    normals = np.concatenate([samples.normals, -np.asarray(obj.mesh.vertex_normals, float)])
    xw = _world_points(R, p, cand)                            # (T, M, 3)
    uv = camera.project(xw)                                   # (T, M, 2)
    r = uv[:, :, None, :] - np.nan_to_num(tips)[:, None, :, :]                      # (T, M, 5, 2)
    loss, scale = _loss(cfg, r.size)
    rho = (loss((r.ravel() / scale) ** 2)[0] * scale ** 2).reshape(r.shape).sum(-1)  # (T, M, 5)
    cost = np.where(vis[:, None, :], rho, 0.0)
    behind = (xw[..., 2] <= 1e-6)[:, :, None] & vis[:, None, :]   # a point behind the camera fits nothing
    cost = np.where(behind, np.inf, cost).sum(0)             # (M, 5)
    cos_max = np.cos(np.radians(cfg.start_angle_deg))
    starts = np.empty((cfg.n_starts, N_CONTACTS, 3))
    for k in range(N_CONTACTS):
        chosen: list[int] = []
        for i in np.argsort(cost[:, k], kind="stable"):
            if all(np.linalg.norm(cand[i] - cand[j]) >= cfg.start_separation
                   or normals[i] @ normals[j] < cos_max for j in chosen):
                chosen.append(int(i))
                if len(chosen) == cfg.n_starts:
                    break
        chosen += [chosen[0]] * (cfg.n_starts - len(chosen))  # a tiny mesh may offer fewer
        starts[:, k] = cand[chosen]
    return starts


def _refine(obj: RigidObject, camera: Camera, R, p, tips, vis, c0: np.ndarray, cfg: ContactFitConfig):
    """Penalised least squares from starts c0 (5, 3) for every finger annotated at least once.

    Returns (refined (5, 3), cost (5,) half the squared residual norm per finger, optimality (5,)),
    NaN for unannotated fingers.
    """
    fingers = np.flatnonzero(vis.any(0))
    rows_t, rows_k = np.nonzero(vis[:, fingers])              # residual pairs (frame, finger index)
    n_img, n_f = len(rows_t), len(fingers)
    target = tips[rows_t, fingers[rows_k]]                    # (n_img, 2)
    w = float(cfg.surface_weight)

    def _fun_jac(x: np.ndarray):
        c = x.reshape(n_f, 3)
        xw = np.einsum("nij,nj->ni", R[rows_t], c[rows_k]) + p[rows_t]
        uv, duv = _project_with_jacobian(camera, xw)
        s, grad_s = _signed_distance(obj, c)
        res = np.concatenate([(uv - target).ravel(), w * s])
        # fingers are independent: the Jacobian is block-diagonal (dense here, it is small)
        jac = np.zeros((2 * n_img + n_f, 3 * n_f))
        blocks = duv @ R[rows_t]                              # (n_img, 2, 3) = dπ/dx · R_t
        cols = 3 * rows_k[:, None] + np.arange(3)
        jac[2 * np.arange(n_img)[:, None], cols] = blocks[:, 0]
        jac[2 * np.arange(n_img)[:, None] + 1, cols] = blocks[:, 1]
        jac[2 * n_img + np.arange(n_f)[:, None], 3 * np.arange(n_f)[:, None] + np.arange(3)] = w * grad_s
        return res, jac

    cache: dict[bytes, tuple] = {}  # least_squares asks for fun and jac at the same x separately

    def _eval(x):
        key = x.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = _fun_jac(x)
        return cache[key]

    loss, scale = _loss(cfg, 2 * n_img)
    sol = least_squares(lambda x: _eval(x)[0], c0[fingers].ravel(), jac=lambda x: _eval(x)[1],
                        method="trf", x_scale="jac", xtol=1e-10, ftol=1e-12, gtol=1e-10,
                        max_nfev=cfg.max_nfev, loss=loss, f_scale=scale)
    owner = np.concatenate([np.repeat(rows_k, 2), np.arange(n_f)])   # finger of every residual
    refined, cost, opt = (np.full((N_CONTACTS, 3), np.nan), np.full(N_CONTACTS, np.nan),
                          np.full(N_CONTACTS, np.nan))
    refined[fingers] = sol.x.reshape(n_f, 3)
    rho = loss((sol.fun / scale) ** 2)[0] * scale ** 2
    cost[fingers] = 0.5 * np.bincount(owner, weights=rho, minlength=n_f)
    opt[fingers] = np.abs(sol.grad).reshape(n_f, 3).max(1)
    return refined, cost, opt


def fingertips_px_to_contacts(
    obj: RigidObject,
    camera: Camera,
    poses: np.ndarray,
    fingertips_px: np.ndarray,
    cfg: ContactFitConfig = ContactFitConfig(),
) -> ContactFit:
    """Contact points on ``obj``'s surface that best explain fingertip pixels under known poses.

    Args:
        obj: the object (mesh in the object frame).
        camera: projection (pixels at its full resolution).
        poses: (T, 7) per-frame ``[p(3) COM, q(4) XYZW]``, world (= camera) frame, m.
        fingertips_px: (T, 5, 2) px; NaN (either coordinate) where a fingertip is not annotated.
        cfg: solver settings.
    Returns:
        ContactFit; fingers with no annotated frame get NaN contacts.
    """
    poses = np.asarray(poses, float)
    tips = np.asarray(fingertips_px, float)
    T = len(poses)
    check_shape("poses", poses, (None, 7))
    check_finite("poses", poses)
    check_shape("fingertips_px", tips, (T, N_CONTACTS, 2))
    vis = np.isfinite(tips).all(-1)                           # (T, 5)
    if not vis.any():
        raise ForceoptError("fingertips_px: no fingertip is annotated in any frame")
    q = poses[:, 3:]
    if np.abs(np.linalg.norm(q, axis=1) - 1.0).max() > 1e-6:
        raise ForceoptError("poses: quaternions (columns 3:7, XYZW) must be unit")
    R, p = unitquat_to_rotmat(q), poses[:, :3]
    best = (np.full((N_CONTACTS, 3), np.nan), np.full(N_CONTACTS, np.inf), np.full(N_CONTACTS, np.nan))
    for c0 in _starts(obj, camera, R, p, tips, vis, cfg):
        refined, cost, opt = _refine(obj, camera, R, p, tips, vis, c0, cfg)
        better = cost < best[1]                               # False for unannotated fingers (NaN)
        for b, new in zip(best, (refined, cost, opt)):
            b[better] = new[better]
    on_surface = closest_surface_points(obj, np.nan_to_num(best[0]))
    solved = vis.any(0)
    contacts = np.where(solved[:, None], on_surface.points, np.nan)
    dist = np.where(solved, on_surface.distances, np.nan)
    return ContactFit(contacts, _rms_px(camera, R, p, contacts, tips, vis), vis.sum(0), dist, best[2])


def _loss(cfg: ContactFitConfig, n_px: int):
    """(loss, f_scale) for scipy ``least_squares``: soft-L1 at ``robust_scale_px`` on the first ``n_px``
    residuals (pixels), plain squares on the rest (the surface penalty); all plain without a scale.
    The loss maps z = (f / f_scale)² to rho, rho', rho'' (3, m); cost = f_scale² · rho."""
    if cfg.robust_scale_px is None:
        return _soft_l1_on_first(0), 1.0
    return _soft_l1_on_first(n_px), float(cfg.robust_scale_px)


def _soft_l1_on_first(n: int):

    def loss(z: np.ndarray) -> np.ndarray:
        out = np.empty((3, len(z)))
        t = 1.0 + z[:n]
        out[0, :n], out[1, :n], out[2, :n] = 2.0 * (np.sqrt(t) - 1.0), t ** -0.5, -0.5 * t ** -1.5
        out[0, n:], out[1, n:], out[2, n:] = z[n:], 1.0, 0.0
        return out

    return loss


def _signed_distance(obj: RigidObject, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (M,) of points c (M, 3) to the surface, m, > 0 outside, and its gradient (M, 3).

    The gradient is the unit vector from the closest point (exact also where that point lies on an edge
    or a vertex, where the face normal would be wrong), the outward face normal on the surface itself.
    """
    sp = closest_surface_points(obj, c)
    n_out = -sp.normals                                       # surface.py's normals point inward
    d = c - sp.points
    sign = np.where((d * n_out).sum(1) < 0.0, -1.0, 1.0)     # the closest face tells inside from outside
    dist = np.linalg.norm(d, axis=1)
    away = dist > 1e-12
    grad = np.where(away[:, None], sign[:, None] * d / np.where(away, dist, 1.0)[:, None], n_out)
    return sign * dist, grad


def _rms_px(camera: Camera, R, p, contacts, tips, vis) -> np.ndarray:
    """(5,) RMS over annotated frames of the pixel distance ‖π(R_t c_k + p_t) − l_{t,k}‖, px."""
    uv = camera.project(_world_points(R, p, np.nan_to_num(contacts)))   # (T, 5, 2)
    d2 = np.where(vis, ((uv - np.nan_to_num(tips)) ** 2).sum(-1), 0.0)
    n = vis.sum(0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, np.sqrt(d2.sum(0) / n), np.nan)
