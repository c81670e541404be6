"""``write_fit_outputs``: the files of one fit, each written atomically.

Layout of ``out_dir``:
    pseudo_label.json  the authors' format {"t0__t1__…__t9": [T−1][5][3]} (N, world frame);
                       not written for a failed fit.
    pseudo_label.meta.json  its sidecar: verdict and reasons, σ̂, prior weights, per-frame net
                       force/torque covariances (N², (N·m)²) and standard deviations — the torque's
                       only where the fit's forces are held in the body frame (``net_torque_observable``).
    result.json        summary (the ``--json`` object), resolved config, prior weights, per-term
                       costs, timings, per-frame keypoint errors, solver history, forces and contacts.
    result.npz         arrays: forces, contacts, velocity0, states, keypoints_px, observed_px,
                       kp_errors_px, init_forces, init_states, net_force_cov, net_torque_cov (body
                       frame only; and force_reference, when one was given).
The folder is written as one set (:func:`write_fit_outputs`).
    fit.png            per-frame keypoint error of the fit and per-finger (and net) force magnitudes,
                       the ground truth dashed when the caller passes it.
    fit.gif            annotated (yellow) and simulated (cyan) keypoints with force arrows per frame
                       (fit solid, ground truth dashed, one scale chosen so the clip's longest arrow
                       stays readable), the finger legend along the bottom; drawn on the clip's video
                       frames when the caller passes them (the single fit and the batch do), else on
                       blank frames.
"""

from __future__ import annotations

import dataclasses
import io
from pathlib import Path

import numpy as np

from forceopt.data.fileio import check_output_dir, json_bytes, npz_bytes, write_dir_atomically
from forceopt.data.pseudo_labels import pseudo_label_bytes
from forceopt.data.show import ClipMedia
from forceopt.fit.result import FitResult
from forceopt.geometry.camera import DATASETFORCE_CAMERA
from forceopt.metrics import per_frame_kp_error_px

GIF_SIZE = (1920, 1080)  # drawing resolution (the annotations'), then zoomed and resized
GIF_SIDE = 448  # px, side of the square GIF frames


def _finite_or_none(x):
    if isinstance(x, float):
        return x if np.isfinite(x) else None
    if isinstance(x, np.ndarray):
        return [_finite_or_none(v) for v in x.tolist()] if x.ndim else _finite_or_none(float(x))
    if isinstance(x, list):
        return [_finite_or_none(v) for v in x]
    return x


def result_record(result: FitResult) -> dict:
    """The JSON-ready record of ``result.json``."""
    return {
        "summary": result.summary_dict(),
        "config": result.config.to_dict(),
        "prior": {"name": result.config.prior, "w_magnitude": result.weights[0], "w_smooth": result.weights[1],
                  "magnitude_reference": "zero" if result.force_reference is None else "given"},
        "term_costs_px2": dict(result.term_costs),
        "timings_s": dataclasses.asdict(result.timings),
        "timestamps": list(result.timestamps),
        "per_frame_kp_error_px": _finite_or_none(
            per_frame_kp_error_px(result.keypoints_px, result.observed_px, np.isfinite(result.observed_px[..., 0]))),
        "history_px2": _finite_or_none(list(result.history)),
        "forces_N": _finite_or_none(result.forces),
        "contacts_m": _finite_or_none(result.contacts),
        "velocity0": _finite_or_none(result.velocity0),
        "trust": _trust(result),
    }


def _trust(result: FitResult) -> dict:
    """Verdict, noise scale and net-wrench uncertainty: what a user of the pseudo-label filters on."""
    u = result.uncertainty
    # world-frame forces: the keypoints do not determine the net torque (FitResult.net_torque_observable),
    # so no uncertainty is claimed for it
    u_torque = u if result.net_torque_observable else None
    return {
        "verdict": None if result.verdict is None else result.verdict.label,
        "reasons": [] if result.verdict is None else list(result.verdict.reasons),
        "notes": [] if result.verdict is None else list(result.verdict.notes),
        "diagnostics": (None if result.verdict is None or result.verdict.diagnostics is None
                        else result.verdict.diagnostics.to_dict()),
        "sigma_px": None if result.noise is None else result.noise.sigma_px,
        "sigma_at_floor": None if result.noise is None else result.noise.at_floor,
        "sigma_estimated": None if result.noise is None else result.noise.estimated,
        "n_outliers": None if result.noise is None else result.noise.n_outliers,
        "residual_rms_px": _finite_or_none(float(result.residual_rms_px)),
        "weight_N": _finite_or_none(float(result.weight_N)),
        "net_force_cov_N2": None if u is None else _finite_or_none(u.net_force_cov),
        "net_force_std_N": None if u is None else _finite_or_none(u.net_force_std()),
        "net_torque_observable": result.net_torque_observable,
        "net_torque_cov_Nm2": None if u_torque is None else _finite_or_none(u_torque.net_torque_cov),
        "net_torque_std_Nm": None if u_torque is None else _finite_or_none(u_torque.net_torque_std()),
    }


def sidecar_record(result: FitResult) -> dict:
    """``pseudo_label.meta.json``: how the pseudo-label beside it was made and how far to trust it."""
    return {
        "sequence": result.sequence, "timestamps": list(result.timestamps), "status": result.status,
        "prior": {"name": result.config.prior, "w_magnitude": result.weights[0], "w_smooth": result.weights[1]},
        "kp_error_px": _finite_or_none(float(result.kp_error_px)), **_trust(result),
    }


def plot_png(result: FitResult, media: ClipMedia | None = None) -> bytes:
    """PNG: per-frame keypoint error (px) and per-finger and net force magnitudes (N); the ground truth's
    (``media.true_forces``) dashed in the same colours when given.

    Drawn on a bare :class:`matplotlib.figure.Figure`, not through pyplot: a library must not choose the
    process's backend, and savefig renders PNG with Agg whatever backend is active or whether a display
    exists (no window, no global figure state, safe in batch workers)."""
    from matplotlib.figure import Figure

    vis = np.isfinite(result.observed_px[..., 0])

    err = per_frame_kp_error_px(result.keypoints_px, result.observed_px, vis)
    fig = Figure(figsize=(10, 3.6), dpi=100)
    a, b = fig.subplots(1, 2)
    a.plot(np.arange(len(err)), err, "o-", label="fit")
    a.set_xlabel("frame")
    a.set_ylabel("keypoint error (px, 1920×1080)")
    a.set_title(f"{result.sequence}: {result.status}", fontsize=8)
    a.legend()
    from forceopt.viz import FINGER_COLOURS, FINGER_NAMES

    t = np.arange(result.forces.shape[0])
    truth = None if media is None else media.true_forces
    for k, name in enumerate(FINGER_NAMES):  # the GIF's finger colours and names: one legend reads both
        colour = np.asarray(FINGER_COLOURS[k % 5]) / 255.0
        b.plot(t, np.linalg.norm(result.forces[:, k], axis=-1), "o-", label=name, color=colour)
        if truth is not None:
            b.plot(t, np.linalg.norm(truth[:, k], axis=-1), "--", color=colour)
    net = np.linalg.norm(result.forces.sum(1), axis=-1)
    b.plot(t, net, "k-", label="net")
    if truth is not None:
        b.plot(t, np.linalg.norm(truth.sum(1), axis=-1), "k--", label="true (dashed)")
    if result.uncertainty is not None and np.isfinite(net).all():
        # ±2σ of |net force| along the net force's direction (the covariance's projection)
        u = result.forces.sum(1) / np.maximum(net, 1e-12)[:, None]
        sd = np.sqrt(np.maximum(np.einsum("ti,tij,tj->t", u, result.uncertainty.net_force_cov, u), 0.0))
        b.fill_between(t, net - 2 * sd, net + 2 * sd, color="k", alpha=0.15, label="net ±2σ")
    b.set_xlabel("frame")
    b.set_ylabel("|force| (N)")
    b.set_title(f"prior: {result.config.prior}", fontsize=8)
    b.legend(fontsize=7)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def gif_frames(result: FitResult, images: list[np.ndarray] | None = None, media: ClipMedia | None = None
               ) -> list[np.ndarray]:
    """(GIF_SIDE, GIF_SIDE, 3) frames with annotated/simulated keypoints and force arrows, zoomed on
    the clip's drawn points, with the finger legend (forceopt.viz helpers; one arrow scale for the fit
    and the truth, :func:`forceopt.viz.auto_force_scale`).

    ``images``: the clip's video frames, T × (H, W, 3) uint8 (any resolution: the overlay is drawn
    with the camera scaled to it), or None to draw on blank frames; ``media``: its images (used when
    ``images`` is None) and ground truth (drawn dashed)."""
    from forceopt.viz import (
        auto_force_scale,
        blank_frame,
        crop_frame,
        draw_legend,
        draw_overlay,
        overlay_bounds,
        overlays_for_sequence,
        zoom_box,
    )

    media = media or ClipMedia()
    images = images if images is not None else media.images
    size = GIF_SIZE if images is None else (images[0].shape[1], images[0].shape[0])
    poses = result.states[:, :7]
    arrows = [(result.forces, result.contacts)]
    if media.true_forces is not None:
        arrows.append((media.true_forces, media.true_contacts))
    scale = auto_force_scale(result.observed_px, poses, DATASETFORCE_CAMERA, size, arrows)
    overlays = overlays_for_sequence(result.observed_px, poses, result.contacts,
                                     DATASETFORCE_CAMERA, size, forces=result.forces,
                                     force_scale=scale, predicted_px=result.keypoints_px,
                                     true_forces=media.true_forces, true_contacts=media.true_contacts)
    box = zoom_box(overlay_bounds(overlays), size)
    frames = []
    for t, o in enumerate(overlays):
        frame, moved = crop_frame(blank_frame(*size) if images is None else images[t], o, box, GIF_SIDE)
        frames.append(draw_legend(draw_overlay(frame, moved), truth=media.true_forces is not None))
    return frames


OUTPUT_NAMES = frozenset({"pseudo_label.json", "pseudo_label.meta.json", "result.json", "result.npz",
                          "fit.png", "fit.gif"})


def check_fit_output_dir(out_dir: str | Path) -> Path:
    """Before a fit: ``out_dir`` can be created or replaced (only earlier fit outputs in it), or a
    one-line ForceoptError. The CLI calls it before any work starts."""
    return check_output_dir(out_dir, OUTPUT_NAMES)


def write_fit_outputs(result: FitResult, out_dir: str | Path, images: list[np.ndarray] | None = None,
                      media: ClipMedia | None = None) -> Path:
    """Write the files of the module docstring into ``out_dir`` as one set; returns it.

    Everything is rendered in memory first, then published together
    (:func:`forceopt.data.fileio.write_dir_atomically`): a kill or a full disk leaves the previous set
    whole, and a failed refit leaves no stale pseudo-label behind.

    ``images``: the clip's video frames T × (H, W, 3) uint8 for the GIF, or None (blank frames);
    ``media``: the clip's frames and ground truth (:func:`forceopt.data.show.clip_media`), for the GIF
    and the plot."""
    out = check_fit_output_dir(out_dir)
    files: dict[str, bytes] = {}
    if result.status != "failed" and np.isfinite(result.forces).all():
        files["pseudo_label.json"] = pseudo_label_bytes({tuple(result.timestamps): result.forces},
                                                        out / "pseudo_label.json")
        files["pseudo_label.meta.json"] = json_bytes(sidecar_record(result))
    files["result.json"] = json_bytes(result_record(result))
    files["result.npz"] = npz_bytes({
        "forces": result.forces, "contacts": result.contacts, "velocity0": result.velocity0,
        "states": result.states, "keypoints_px": result.keypoints_px, "observed_px": result.observed_px,
        "kp_errors_px": result.kp_errors_px, "init_forces": result.init_forces,
        "init_states": result.init_states,
        **({} if result.force_reference is None else {"force_reference": result.force_reference}),
        **({} if result.uncertainty is None else {"net_force_cov": result.uncertainty.net_force_cov}),
        **({} if result.uncertainty is None or not result.net_torque_observable
           else {"net_torque_cov": result.uncertainty.net_torque_cov})})
    files["fit.png"] = plot_png(result, media)
    if np.isfinite(result.states).all():
        from forceopt.viz import gif_bytes

        files["fit.gif"] = gif_bytes(gif_frames(result, images, media), fps=5)
    return write_dir_atomically(out, files, OUTPUT_NAMES)
