"""The friction-cone wrench distribution: exact reproduction, cones, null-space squeeze, infeasibility."""

from __future__ import annotations

import numpy as np
import pytest

from forceopt.errors import ForceoptError
from forceopt.objects.rigid import RigidObject
from forceopt.objects.surface import closest_surface_points
from forceopt.wrench import (
    WrenchDistributor,
    contact_forces_to_wrench,
    contact_frames,
    distribute_wrench,
    friction_cone_margin,
    grasp_matrix,
    normal_and_tangential,
)
from tests.common import assert_close, rng

CONE_TOL = 1e-6  # N: interior-point solutions sit on the cone boundary up to the solver's tolerance


def _pinch(T: int, seed: int = 0):
    """A box held by a thumb on its -x face and four fingers on its +x face, randomly rotated per frame."""
    from scipy.spatial.transform import Rotation

    box = RigidObject.box("box", [0.06, 0.10, 0.20], 0.5)
    c = np.array([[-0.03, 0.0, 0.0], [0.03, 0.02, 0.04], [0.03, 0.0, 0.01],
                  [0.03, -0.01, -0.02], [0.03, -0.02, -0.05]])
    surf = closest_surface_points(box, c)
    R = Rotation.random(T, random_state=seed).as_matrix()
    r = np.einsum("tij,kj->tki", R, surf.points)
    n = np.einsum("tij,kj->tki", R, surf.normals)
    return box, r, n


def test_grasp_matrix_matches_cross_products():
    g = rng(1)
    r, f = g.normal(size=(4, 5, 3)), g.normal(size=(4, 5, 3))
    w = np.einsum("tij,tj->ti", grasp_matrix(r), f.reshape(4, -1))
    assert_close(w, contact_forces_to_wrench(f, r), atol=1e-12)
    assert_close(w[:, 3:], np.cross(r, f).sum(1), atol=1e-12)


def test_feasible_wrench_reproduced_inside_cones():
    T, mu = 40, 0.8
    box, r, n = _pinch(T)
    g = rng(2)
    w = np.zeros((T, 6))
    w[:, :3] = -box.mass * np.array([0.0, 9.81, 0.0]) + g.normal(0, 1.0, (T, 3))
    w[:, 3:] = g.normal(0, 0.02, (T, 3))
    sol = distribute_wrench(w, r, n, mu=mu, min_normal=0.1)
    assert sol.status == "optimal" and sol.feasible
    assert_close(contact_forces_to_wrench(sol.forces, r), w, atol=1e-7, what="wrench")
    fn, _ = normal_and_tangential(sol.forces, n)
    assert fn.min() >= 0.1 - CONE_TOL
    assert friction_cone_margin(sol.forces, n, mu).min() >= -CONE_TOL


def test_batched_equals_per_frame_dpp():
    T = 5
    _, r, n = _pinch(T, seed=3)
    w = np.tile([0.0, -4.9, 0.0, 0.0, 0.0, 0.0], (T, 1))
    grip = np.full((T, 5), 3.0)
    batch = distribute_wrench(w, r, n, mu=0.6, grip=grip)
    d = WrenchDistributor(5, mu=0.6)
    for t in range(T):
        one = d.solve(w[t], r[t], n[t], grip=grip[t])
        # same optimum; the two interior-point runs stop at different iterates within CLARABEL's 1e-8 gap
        assert_close(one.forces[0], batch.forces[t], atol=1e-4, what=f"frame {t}")


def test_squeeze_lies_in_null_space_and_tracks_grip():
    T = 6
    _, r, n = _pinch(T, seed=4)
    w = np.tile([0.0, -4.9, 0.0, 0.0, 0.0, 0.0], (T, 1))
    plain = distribute_wrench(w, r, n, mu=0.8)
    grip = np.full((T, 5), 8.0)
    gripped = distribute_wrench(w, r, n, mu=0.8, grip=grip)
    squeeze = (gripped.forces - plain.forces).reshape(T, -1)
    G = grasp_matrix(r)
    assert_close(np.einsum("tij,tj->ti", G, squeeze), np.zeros((T, 6)), atol=1e-6, what="G @ squeeze")
    fn_plain, _ = normal_and_tangential(plain.forces, n)
    fn_grip, _ = normal_and_tangential(gripped.forces, n)
    # the squeeze adds normal force on every finger (the grip prior is what makes it non-zero)
    assert (fn_grip > fn_plain + 1.0).all()
    assert friction_cone_margin(gripped.forces, n, 0.8).min() >= -CONE_TOL


def test_nearest_split_keeps_the_wrench_and_moves_only_what_is_outside():
    # A split that reproduces the wrench but leaves the cones (the thumb pulls sideways) is moved inside
    # with the same wrench; a split already inside comes back unchanged (distance 0 is optimal).
    T, mu = 4, 0.8
    _, r, n = _pinch(T, seed=5)
    w = np.tile([0.0, -4.9, 0.0, 0.0, 0.0, 0.0], (T, 1))
    inside = distribute_wrench(w, r, n, mu=mu, grip=np.full((T, 5), 4.0)).forces
    same = distribute_wrench(w, r, n, mu=mu, reference=inside)
    assert_close(same.forces, inside, atol=1e-5, what="a feasible reference")
    G = grasp_matrix(r)
    tangent = contact_frames(n)[:, 0, :, 1]  # (T, 3) a sideways direction at the thumb
    # a squeeze along the null space of G that pushes the thumb far out of its cone
    push = np.zeros((T, 15))
    push[:, :3] = 20.0 * tangent
    P = np.eye(15) - np.linalg.pinv(G) @ G  # (T, 15, 15) projector onto null(G)
    outside = inside + np.einsum("tij,tj->ti", P, push).reshape(T, 5, 3)
    assert_close(contact_forces_to_wrench(outside, r), w, atol=1e-9)
    assert friction_cone_margin(outside, n, mu).min() < -1.0
    moved = distribute_wrench(contact_forces_to_wrench(outside, r), r, n, mu=mu, reference=outside)
    assert moved.status == "optimal" and moved.feasible
    assert_close(contact_forces_to_wrench(moved.forces, r), w, atol=1e-7, what="wrench")
    assert friction_cone_margin(moved.forces, n, mu).min() >= -CONE_TOL
    # nearer to the reference than the minimum-norm split is (the reference is what it stays close to)
    plain = distribute_wrench(w, r, n, mu=mu).forces
    assert np.linalg.norm(moved.forces - outside) < np.linalg.norm(plain - outside) - 1e-3


def test_infeasible_frame_reports_residual():
    # all five fingers on the +x face (normals -x): they cannot pull the box towards +x
    box = RigidObject.box("box", [0.06, 0.10, 0.20], 0.5)
    c = np.array([[0.03, 0.02, 0.04], [0.03, 0.0, 0.01], [0.03, -0.01, -0.02],
                  [0.03, -0.02, -0.05], [0.03, 0.03, -0.05]])
    surf = closest_surface_points(box, c)
    r = np.broadcast_to(surf.points, (3, 5, 3))
    n = np.broadcast_to(surf.normals, (3, 5, 3))
    w = np.array([[-2.0, 0.0, 0.0, 0.0, 0.0, 0.0],   # push: feasible
                  [3.0, 0.0, 0.0, 0.0, 0.0, 0.0],    # pull: infeasible
                  [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0]])  # weaker push: feasible
    sol = distribute_wrench(w, r, n, mu=0.8)
    assert sol.status == "soft"
    assert list(sol.exact) == [True, False, True]
    assert_close(sol.residual[1, :3], [3.0, 0.0, 0.0], atol=1e-4, what="best residual of the pull")
    assert friction_cone_margin(sol.forces, n, 0.8).min() >= -CONE_TOL
    one = WrenchDistributor(5, mu=0.8).solve(w[1], r[1], n[1])
    assert one.status == "soft" and not one.feasible


def test_bad_inputs_raise():
    _, r, n = _pinch(2)
    with pytest.raises(ForceoptError, match="wrench"):
        distribute_wrench(np.zeros((2, 5)), r, n)
    with pytest.raises(ForceoptError, match="mu"):
        distribute_wrench(np.zeros((2, 6)), r, n, mu=-1.0)
    with pytest.raises(ForceoptError, match="normals"):
        distribute_wrench(np.zeros((2, 6)), r, np.zeros_like(n))


def test_solution_does_not_depend_on_earlier_solves():
    """Bit-identical answers whatever was solved before (the generator's output must not depend on how
    recordings are scheduled over processes)."""
    _, r, n = _pinch(3, seed=6)
    w = np.array([0.0, -4.9, 0.0, 0.01, 0.0, 0.0])
    fresh = WrenchDistributor(5, mu=0.8).solve(w, r[0], n[0], grip=np.full(5, 2.0)).forces
    used = WrenchDistributor(5, mu=0.8)
    for t in (1, 2):
        used.solve(-w, r[t], n[t], grip=np.full(5, 5.0))
    assert np.array_equal(used.solve(w, r[0], n[0], grip=np.full(5, 2.0)).forces, fresh)
