"""How much of a split's true net wrench a model could learn beyond the static hold (no training).

Per clip, the static hold's error is the true net-wrench residual itself: mean over frames of ‖F + m g‖
and of ‖τ‖ (τ about the COM, world frame). Against it, as ratios:
- ``clip_mean``: each clip's own mean residual, held over its frames (the best a predictor that only
  knows the clip's average could do);
- ``smooth3``: a 3-frame moving average of the truth (how much of it changes from frame to frame);
- ``probe``: a ridge regression fitted on the train split, from each silhouette-moment channel's cubic
  fit over the clip (and the object) to the clip's per-frame residual, scored on ``--split``: a linear
  read-out of what the perception stand-in shows of the motion;
- with ``--run DIR`` (a trained run's ``predictions_test.npz``, ``--split test``): its predicted net
  force, raw and low-passed over 3 and 5 frames (how much of its error changes from frame to frame).
Prints one JSON object.

    python bench/learn_signal.py --data runs/data/synth_paper --split val
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from forceopt.cli.guard import run_guarded
from learn.backbone import Backbone
from learn.config import BackboneConfig, DataConfig
from learn.data import ClipDataset
from learn.features import FeatureCache
from learn.metrics import net_torque


def residuals(ds: ClipDataset) -> tuple[np.ndarray, np.ndarray]:
    """(n_clips, T−1, 6) the true net-wrench residual [(F + m g)/(m|g|), τ/(m|g|·0.1 m)] and (n_clips,) m|g|."""
    g = np.asarray(ds.reader.config.sim.gravity, float)
    out, mg = [], []
    for s in ds.sequences:
        tau = net_torque(s.gt_forces, s.contacts, s.gt_states)
        w = s.object.mass * np.linalg.norm(g)
        out.append(np.concatenate([(s.gt_forces.sum(1) + s.object.mass * g) / w, tau / (0.1 * w)], 1))
        mg.append(w)
    return np.array(out), np.array(mg)


def clip_features(ds: ClipDataset, channels: list[int] | None) -> np.ndarray:
    """(n_clips, 4·C + objects) each moments channel's cubic-in-time coefficients over the clip, one-hot object."""
    table = FeatureCache(Backbone(BackboneConfig(name="moments")), ds.config.image_size).features(
        ds.frame_paths, progress=False).float().numpy()
    table = table.reshape(len(table), -1)
    if channels is not None:
        table = table[:, channels]
    rows = []
    for s, frames in zip(ds.sequences, ds._frame_rows):
        f = table[np.asarray(frames)]
        t = np.arange(len(f)) - (len(f) - 1) / 2
        coef = np.linalg.lstsq(np.vander(t, 4, increasing=True), f, rcond=None)[0]
        rows.append(np.concatenate([coef.ravel(), np.eye(len(ds.objects.names))[ds.objects.index(s.object.name)]]))
    return np.array(rows)


def ratios(pred: np.ndarray, truth: np.ndarray, mg: np.ndarray) -> dict:
    """Mean error of ``pred`` over the static hold's (pred = 0), net force and net torque."""
    f = lambda x: (np.linalg.norm(x[..., :3], axis=-1) * mg[:, None]).mean()
    t = lambda x: np.linalg.norm(x[..., 3:], axis=-1).mean()
    return {"net_force": float(f(pred - truth) / f(truth)), "net_torque": float(t(pred - truth) / t(truth))}


def lowpass(x: np.ndarray, k: int) -> np.ndarray:
    """(T, ·) moving average over 2k + 1 frames, the ends repeated."""
    p = np.concatenate([x[:1]] * k + [x] + [x[-1:]] * k)
    return np.mean([p[i:i + len(x)] for i in range(2 * k + 1)], 0)


def run_smoothing(run: str, ds: ClipDataset) -> dict:
    """A run's predicted net force vs the truth, raw and low-passed, as ratios to the static hold's error."""
    z = np.load(f"{run}/predictions_test.npz", allow_pickle=False)
    by_id = {s.id: s for s in ds.sequences}
    g = np.asarray(ds.reader.config.sim.gravity, float)
    err = {"raw": [], "lowpass3": [], "lowpass5": [], "static_hold": []}
    for cid, forces in zip(z["ids"], z["forces"]):
        s = by_id[str(cid)]
        truth, pred = s.gt_forces.sum(1), forces.sum(1)
        for name, f in (("raw", pred), ("lowpass3", lowpass(pred, 1)), ("lowpass5", lowpass(pred, 2)),
                        ("static_hold", np.broadcast_to(-s.object.mass * g, truth.shape))):
            err[name].append(np.linalg.norm(f - truth, axis=1).mean())
    base = np.mean(err.pop("static_hold"))
    return {"run": run, "clips": len(z["ids"]), **{k: float(np.mean(v) / base) for k, v in err.items()}}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="bench/learn_signal.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True, help="a synthetic DatasetForce root (the truth is needed)")
    p.add_argument("--split", default="val")
    p.add_argument("--channels", default="0,1,2", help="moments channels of the probe (default: log-area, "
                   "centroid x, y; 'all' for the 10)")
    p.add_argument("--ridge", type=float, default=0.1, help="ridge weight per sample on standardised inputs")
    p.add_argument("--run", action="append", default=[], help="a trained run's folder (repeatable; --split test)")
    args = p.parse_args(argv)

    def body() -> int:
        tr = ClipDataset(args.data, "train", DataConfig(), load_frames=False)
        ev = ClipDataset(args.data, args.split, DataConfig(), load_frames=False)
        y_ev, mg = residuals(ev)
        out = {"data": args.data, "split": args.split, "clips": len(ev.sequences),
               "static_hold": {"net_force_N": float((np.linalg.norm(y_ev[..., :3], axis=-1) * mg[:, None]).mean()),
                               "net_torque_Nm": float((np.linalg.norm(y_ev[..., 3:], axis=-1)
                                                       * 0.1 * mg[:, None]).mean())},
               "clip_mean": ratios(np.broadcast_to(y_ev.mean(1, keepdims=True), y_ev.shape), y_ev, mg),
               "smooth3": ratios(np.stack([lowpass(y, 1) for y in y_ev]), y_ev, mg)}
        ch = None if args.channels == "all" else [int(c) for c in args.channels.split(",")]
        y_tr, _ = residuals(tr)
        x_tr, x_ev = clip_features(tr, ch), clip_features(ev, ch)
        mu, sd = x_tr.mean(0), x_tr.std(0) + 1e-9
        x_tr, x_ev = (x_tr - mu) / sd, (x_ev - mu) / sd
        Y = y_tr.reshape(len(y_tr), -1)
        B = np.linalg.solve(x_tr.T @ x_tr + args.ridge * len(x_tr) * np.eye(x_tr.shape[1]), x_tr.T @ (Y - Y.mean(0)))
        out["probe"] = {"channels": args.channels, "ridge": args.ridge,
                        **ratios((x_ev @ B + Y.mean(0)).reshape(y_ev.shape), y_ev, mg)}
        out["runs"] = [run_smoothing(r, ev) for r in args.run]
        print(json.dumps(out, sort_keys=True))
        return 0

    return run_guarded("bench/learn_signal.py", body)


if __name__ == "__main__":
    sys.exit(main())
