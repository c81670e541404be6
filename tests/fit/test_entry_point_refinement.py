"""Every least_squares entry point runs the refinement stage (issue 23): fitted contacts and the
FD-PyBullet model as well as the default path.

``FitResult.free_net_force`` is the refinement's record (None when it did not run), ``evidence`` its
choice of the smoothness weight on noisy data.
"""

from __future__ import annotations

import numpy as np
import pytest

from forceopt.fit import FitConfig, fit_sequence
from forceopt.objects.surface import closest_surface_points
from tests.fit.synthetic import make_sequence, with_far_click


def test_fit_contacts_refines_at_the_contacts_it_found():
    seq, where = with_far_click(make_sequence(2, n_frames=7), frame=4)
    r = fit_sequence(seq, FitConfig(fit_contacts=True, rescue=False))
    assert r.config.fit_contacts and r.free_net_force is not None  # the refinement ran
    assert r.noise.outliers[where]  # its outlier test judged the click against the trajectory
    assert closest_surface_points(seq.object, r.contacts).distances.max() < 1e-9  # still on the mesh
    assert r.ground_truth.net_force_rel_error < 0.01 and r.kp_error_px < 0.05  # the clean clip, exactly
    assert r.cone_violation_N < 0.05 * r.weight_N


def test_fit_contacts_without_refine_skips_it():
    r = fit_sequence(make_sequence(0, n_frames=6), FitConfig(fit_contacts=True, refine=False))
    assert r.free_net_force is None and r.evidence is None


def test_fd_pybullet_runs_the_same_estimator_as_the_casadi_model():
    """Noisy data, so the evidence chooses the smoothness weight: both models must choose the same one
    (to its search's rounding) and end at the same forces (their physics agree to 1e-12; the Jacobians differ by the FD error)."""
    seq = make_sequence(3, n_frames=6, noise_px=1.0)
    pb = fit_sequence(seq, FitConfig(sim="pybullet"))
    exact = fit_sequence(seq, FitConfig())
    assert pb.config.sim == "pybullet" and pb.free_net_force is not None and pb.evidence is not None
    assert pb.evidence.lambda_smooth == pytest.approx(exact.evidence.lambda_smooth, rel=1e-6)
    net_pb, net_exact = pb.forces.sum(1), exact.forces.sum(1)
    assert np.linalg.norm(net_pb - net_exact) <= 1e-5 * np.linalg.norm(net_exact)
    assert np.linalg.norm(pb.forces - exact.forces) <= 1e-3 * np.linalg.norm(exact.forces)
