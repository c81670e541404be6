"""``forceopt fit``: the --json record, the files, exit codes."""

from __future__ import annotations

import json

import numpy as np

from forceopt.cli.main import main
from forceopt.data.datasetforce import DatasetForce

REQUIRED = {"sequence", "status", "kp_error_px", "kp_error_init_px", "seconds", "iterations",
            "net_force_rel_error", "net_torque_rel_error", "contact_force_rel_error", "rotation_error",
            "translation_error_m"}


def _first_id(root):
    return DatasetForce(root).sequence_ids("test")[0]


def test_fit_json_and_files(micro_dataset, tmp_path, capsys):
    sid = _first_id(micro_dataset)
    out = tmp_path / "fit"
    code = main(["fit", "--sequence", sid, "--data", str(micro_dataset), "--out", str(out), "--json"])
    record = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == 0
    assert REQUIRED <= set(record)
    assert record["sequence"] == sid
    for name in ("pseudo_label.json", "result.json", "result.npz", "fit.png", "fit.gif"):
        assert (out / name).stat().st_size > 0
    labels = json.loads((out / "pseudo_label.json").read_text())
    (key, forces), = labels.items()
    assert len(key.split("__")) == 10 and np.asarray(forces).shape == (9, 5, 3)
    saved = json.loads((out / "result.json").read_text())
    assert saved["config"]["prior"] == "smooth" and saved["prior"]["w_magnitude"] > 0  # the default prior
    assert saved["trust"]["verdict"] in ("ok", "suspect") and saved["trust"]["sigma_px"] > 0
    meta = json.loads((out / "pseudo_label.meta.json").read_text())
    assert np.asarray(meta["net_force_cov_N2"]).shape == (9, 3, 3)


def test_unknown_sequence_is_one_line(micro_dataset, capsys):
    code = main(["fit", "--sequence", "standin_005_tomato_soup_can-c000-t00", "--data", str(micro_dataset)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "did you mean" in err


def test_solver_failure_is_recorded_and_exits_1(micro_dataset, tmp_path, capsys, monkeypatch):
    from forceopt.fit.solvers.result import FAILED, SolverResult
    from forceopt.fit.stages import solve

    real = solve.solve_scipy

    def failing(objective, x0, **kw):  # the full solve fails; per-frame warm starts still run
        if objective.layout.n_transitions > 1:
            return SolverResult("scipy", x0, FAILED, "injected failure", 0, 0, float("nan"), (), 0.0)
        return real(objective, x0, **kw)

    monkeypatch.setattr(solve, "solve_scipy", failing)
    sid = _first_id(micro_dataset)
    out = tmp_path / "failed"
    code = main(["fit", "--sequence", sid, "--data", str(micro_dataset), "--out", str(out), "--json"])
    record = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == 1 and record["status"] == "failed" and "injected" in record["message"]
    assert (out / "result.json").exists() and not (out / "pseudo_label.json").exists()


def test_fit_gif_is_drawn_on_the_clip_frames(micro_dataset, tmp_path):
    """The CLI passes the dataset's rendered frames to the GIF: it differs from the blank-frame GIF."""
    from PIL import Image

    from forceopt.fit import FitConfig, fit_sequence
    from forceopt.fit.outputs import gif_frames

    ds = DatasetForce(micro_dataset)
    seq = ds.load(_first_id(micro_dataset))
    result = fit_sequence(seq, FitConfig(max_iter=2))
    with Image.open(ds.frame_path(seq.frames[0])) as im:
        first = np.asarray(im.convert("RGB"))
    images = [first] * seq.n_frames
    on_images, blank = gif_frames(result, images), gif_frames(result, None)
    assert len(on_images) == seq.n_frames and on_images[0].shape == blank[0].shape
    assert np.abs(on_images[0].astype(int) - blank[0].astype(int)).mean() > 1.0
    # with the clip's media (the path the CLI and the batch take): its frames, and the truth drawn on top
    from forceopt.data.show import clip_media
    from forceopt.viz import draw_legend

    media = clip_media(ds, seq)
    assert media.images is not None and len(media.images) == seq.n_frames and media.true_forces is not None
    with_truth, frames_only = gif_frames(result, media=media), gif_frames(result, media.images)
    assert np.abs(with_truth[0].astype(int) - frames_only[0].astype(int)).mean() > 0.05
    assert (with_truth[0][-12:] == draw_legend(with_truth[0], truth=True)[-12:]).all()  # the legend is drawn
