"""Contact points from fingertip pixels: exact recovery, noise, surface constraint, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from forceopt.annotate.contacts import ContactFitConfig, fingertips_px_to_contacts
from forceopt.errors import ForceoptError
from forceopt.geometry.camera import DATASETFORCE_CAMERA
from forceopt.objects.rigid import RigidObject
from forceopt.objects.surface import closest_surface_points
from tests.annotate.synthetic import box_object, clip_poses, project_object_points, true_contacts
from tests.common import assert_close, rng

OBJECTS = {
    "box": box_object,
    "cylinder": lambda: RigidObject.cylinder("test_cyl", 0.04, 0.15, 0.4),
}


def _clip(obj, seed: int, n_frames: int = 12, drop: float = 0.3):
    g = rng(seed)
    poses = clip_poses(n_frames, g)
    contacts = true_contacts(obj, g)
    tips = project_object_points(poses, contacts)
    tips[g.random((n_frames, 5)) < drop] = np.nan  # fingertips hidden in some frames
    tips[0] = project_object_points(poses[:1], contacts)[0]  # every finger seen at least once
    return poses, contacts, tips, g


def _cost(obj, poses, contacts, tips):
    """Σ over annotated (t, k) of the squared pixel error — the objective being minimised."""
    d2 = ((project_object_points(poses, contacts) - tips) ** 2).sum(-1)
    return np.nansum(d2, axis=0)


@pytest.mark.parametrize("name", sorted(OBJECTS))
@pytest.mark.parametrize("seed", [0, 1])
def test_noise_free_pixels_recover_true_contacts(name, seed):
    obj = OBJECTS[name]()
    poses, contacts, tips, _ = _clip(obj, seed)
    fit = fingertips_px_to_contacts(obj, DATASETFORCE_CAMERA, poses, tips)
    assert fit.solved.all()
    assert fit.errors_m(contacts).max() <= 1e-4
    assert fit.rms_px.max() <= 1e-3
    assert closest_surface_points(obj, fit.contacts).distances.max() <= 1e-9


@pytest.mark.parametrize("name", sorted(OBJECTS))
def test_two_px_noise_stays_within_millimetres_on_the_surface(name):
    obj = OBJECTS[name]()
    poses, contacts, tips, g = _clip(obj, seed=3, n_frames=20)
    noisy = tips + g.normal(scale=2.0, size=tips.shape)
    plain = ContactFitConfig(robust_scale_px=None)  # the paper's sum of squares
    fit = fingertips_px_to_contacts(obj, DATASETFORCE_CAMERA, poses, noisy, plain)
    assert fit.errors_m(contacts).max() <= 5e-3
    assert closest_surface_points(obj, fit.contacts).distances.max() <= 1e-9
    # the optimum on the surface fits the noisy pixels at least as well as the truth does
    assert (_cost(obj, poses, fit.contacts, noisy) <= _cost(obj, poses, contacts, noisy) * (1 + 1e-9)).all()
    assert (1.0 < fit.rms_px).all() and (fit.rms_px < 2.0 * 2 * np.sqrt(2)).all()


def test_robust_loss_resists_an_outlier_click():
    obj = box_object()
    poses, contacts, tips, g = _clip(obj, seed=11, n_frames=20, drop=0.0)
    noisy = tips + g.normal(scale=2.0, size=tips.shape)
    noisy[5, :, 0] += 70.0  # one frame clicked 70 px off for every finger
    robust = fingertips_px_to_contacts(obj, DATASETFORCE_CAMERA, poses, noisy)
    plain = fingertips_px_to_contacts(obj, DATASETFORCE_CAMERA, poses, noisy,
                                      ContactFitConfig(robust_scale_px=None))
    assert robust.errors_m(contacts).max() <= 5e-3
    assert np.median(robust.errors_m(contacts)) < 0.5 * np.median(plain.errors_m(contacts))
    assert closest_surface_points(obj, robust.contacts).distances.max() <= 1e-9


def test_single_view_gives_a_surface_point_on_the_ray_and_unseen_finger_is_nan():
    obj = box_object()
    poses, contacts, tips, _ = _clip(obj, seed=5, n_frames=6, drop=0.0)
    tips[1:, 2] = np.nan     # finger 2 annotated in frame 0 only
    tips[:, 4] = np.nan      # finger 4 never annotated
    fit = fingertips_px_to_contacts(obj, DATASETFORCE_CAMERA, poses, tips)
    assert fit.n_frames.tolist() == [6, 6, 1, 6, 0]
    assert fit.solved.tolist() == [True, True, True, True, False]
    assert np.isnan(fit.contacts[4]).all() and np.isnan(fit.rms_px[4])
    assert fit.rms_px[2] <= 1e-3  # reprojects onto its one annotation
    assert closest_surface_points(obj, fit.contacts[:4]).distances.max() <= 1e-9
    assert_close(fit.contacts[[0, 1, 3]], contacts[[0, 1, 3]], atol=1e-4)


def test_seeded_and_deterministic():
    obj = box_object()
    poses, _, tips, g = _clip(obj, seed=7)
    noisy = tips + g.normal(scale=2.0, size=tips.shape)
    a = fingertips_px_to_contacts(obj, DATASETFORCE_CAMERA, poses, noisy, ContactFitConfig(seed=4))
    b = fingertips_px_to_contacts(obj, DATASETFORCE_CAMERA, poses, noisy, ContactFitConfig(seed=4))
    assert np.array_equal(a.contacts, b.contacts)


def test_projection_jacobian_matches_central_differences():
    from forceopt.annotate.contacts import _project_with_jacobian

    cam = DATASETFORCE_CAMERA
    x = rng(9).normal(scale=[0.3, 0.2, 0.05], size=(50, 3)) + [0.0, 0.0, 0.7]  # wide field: distortion matters
    uv, jac = _project_with_jacobian(cam, x)
    assert_close(uv, cam.project(x), atol=1e-12)
    h = 1e-6
    fd = np.stack([(cam.project(x + h * e) - cam.project(x - h * e)) / (2 * h) for e in np.eye(3)], axis=-1)
    assert_close(jac, fd, atol=1e-4, rtol=1e-7, what="d(u, v)/dx")


def test_bad_input_is_a_one_line_error():
    obj = box_object()
    poses, _, tips, _ = _clip(obj, seed=0, n_frames=4)
    cam = DATASETFORCE_CAMERA
    with pytest.raises(ForceoptError, match=r"fingertips_px: expected shape \(4, 5, 2\)"):
        fingertips_px_to_contacts(obj, cam, poses, tips[:, :4])
    with pytest.raises(ForceoptError, match="no fingertip is annotated"):
        fingertips_px_to_contacts(obj, cam, poses, np.full_like(tips, np.nan))
    bad = poses.copy()
    bad[:, 3:] *= 2.0
    with pytest.raises(ForceoptError, match="must be unit"):
        fingertips_px_to_contacts(obj, cam, bad, tips)
    with pytest.raises(ForceoptError, match="n_samples"):
        ContactFitConfig(n_samples=0)
