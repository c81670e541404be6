"""``python -m learn.probe --json``: do pretrained features carry more than random ones? A linear probe.

Two targets: each frame's pose, and the motion between consecutive frames (read from the difference of
their features).

For each backbone variant, the frozen features of every frame (avg-pooled to 2×2, so a little layout
survives) are mapped by ridge regression to the frame's annotated object pose — COM position (m) and
rotation matrix (9), each target standardised on the train split — fitted on the train split's frames
and scored on the test split's frames as R² (1 = perfect, 0 = the train mean). The ridge weight is
chosen on the val split. Variants: EfficientNet-Lite0 with its ImageNet weights vs the same network
randomly initialised, and the random ResNet18 of the ``tiny`` preset.
"""

from __future__ import annotations

import contextlib
import io
import json
import sys

import numpy as np
import torch

from forceopt.cli.guard import OneLineParser, run_guarded
from forceopt.geometry.rotations import unitquat_to_rotmat
from learn.data import ClipDataset, load_frame


def _frames_and_targets(ds: ClipDataset, max_frames: int | None = None):
    paths, targets, seen = [], [], set()
    for s in ds.sequences:
        for f, pose in zip(s.frames, s.poses):
            if f in seen:
                continue
            seen.add(f)
            paths.append(ds.reader.frame_path(f))
            targets.append(np.concatenate([pose[:3], unitquat_to_rotmat(pose[3:7]).reshape(-1)]))
    if max_frames is not None and len(paths) > max_frames:
        keep = np.linspace(0, len(paths) - 1, max_frames).round().astype(int)  # evenly, deterministic
        paths, targets = [paths[i] for i in keep], [targets[i] for i in keep]
    return paths, np.asarray(targets)


def _motion_pairs(ds: ClipDataset, max_pairs: int | None = None):
    """Consecutive frames (t, t+1) of every sequence, once each: their paths and the motion between them,
    [Δp (m), rotation vector of R_{t+1} R_tᵀ (rad)] in the camera frame."""
    from scipy.spatial.transform import Rotation

    pairs, targets, seen = [], [], set()
    for s in ds.sequences:
        for t in range(len(s.frames) - 1):
            if s.frames[t] in seen:
                continue
            seen.add(s.frames[t])
            pairs.append((ds.reader.frame_path(s.frames[t]), ds.reader.frame_path(s.frames[t + 1])))
            a, b = s.poses[t], s.poses[t + 1]
            rel = Rotation.from_quat(b[3:7]) * Rotation.from_quat(a[3:7]).inv()
            targets.append(np.concatenate([b[:3] - a[:3], rel.as_rotvec()]))
    if max_pairs is not None and len(pairs) > max_pairs:
        keep = np.linspace(0, len(pairs) - 1, max_pairs).round().astype(int)
        pairs, targets = [pairs[i] for i in keep], [targets[i] for i in keep]
    return pairs, np.asarray(targets)


def _ridge_r2(X: dict, T: dict) -> dict:
    """Dual ridge from features X[split] (n, F) to targets T[split] (n, D), both standardised on train,
    the weight chosen on val: {"r2_test", "alpha"}."""
    mu, sd = T["train"].mean(0), T["train"].std(0) + 1e-9
    xm, xs = X["train"].mean(0), X["train"].std(0) + 1e-6
    Z = {s: (X[s] - xm) / xs for s in X}
    Y = {s: (T[s] - mu) / sd for s in T}

    def fit(alpha):
        K = Z["train"] @ Z["train"].T  # dual ridge: few frames, many features
        a = np.linalg.solve(K + alpha * np.eye(len(K)), Y["train"])
        return lambda z: (z @ Z["train"].T) @ a

    def r2(pred, y):
        return float(1 - ((pred - y) ** 2).sum() / ((y - Y["train"].mean(0)) ** 2).sum())

    alphas = [10.0 ** k for k in range(-1, 6)]
    best = max(alphas, key=lambda a: r2(fit(a)(Z["val"]), Y["val"]))
    return {"r2_test": r2(fit(best)(Z["test"]), Y["test"]), "alpha": best}


def _features(net_features, paths, batch=16):
    out = []
    for i in range(0, len(paths), batch):
        x = torch.stack([load_frame(p, 224) for p in paths[i:i + batch]])
        with torch.no_grad():
            f = net_features(x)
        out.append(torch.nn.functional.adaptive_avg_pool2d(f, 2).flatten(1).numpy())
    return np.concatenate(out)


def _variants():
    from efficientnet_lite_pytorch import EfficientNet

    from learn.backbone import Backbone, EfficientNetLite0, ResNet18
    from learn.config import BackboneConfig

    pre = Backbone(BackboneConfig(name="efficientnet_lite0"))
    torch.manual_seed(0)
    with contextlib.redirect_stdout(io.StringIO()):
        rnd = EfficientNet.from_name("efficientnet-lite0").eval()
    r18 = Backbone(BackboneConfig(name="resnet18"))
    return {
        "efficientnet_lite0_imagenet": pre.features,
        "efficientnet_lite0_random": lambda x: rnd.extract_features(EfficientNetLite0.normalize(x)),
        "resnet18_random": lambda x: r18.net.features(ResNet18.normalize(x)),
    }


def probe(root=None, max_frames: int | None = None) -> dict:
    """{variant: {"r2_test", "alpha"} of the pose, and {"motion": {"r2_test", "alpha"}} of the frame-to-frame
    motion (the probe reads the difference of the two frames' features)} plus the frame and pair counts
    (at most ``max_frames`` per split)."""
    splits = {s: ClipDataset(root, s, load_frames=False) for s in ("train", "val", "test")}
    data = {s: _frames_and_targets(d, max_frames) for s, d in splits.items()}
    pairs = {s: _motion_pairs(d, max_frames) for s, d in splits.items()}
    out = {"frames": {s: len(d[0]) for s, d in data.items()}, "pairs": {s: len(p[0]) for s, p in pairs.items()}}
    for name, fn in _variants().items():
        X = {s: _features(fn, data[s][0]) for s in data}
        out[name] = _ridge_r2(X, {s: data[s][1] for s in data})
        D = {s: _features(fn, [b for _, b in pairs[s][0]]) - _features(fn, [a for a, _ in pairs[s][0]])
             for s in pairs}
        out[name]["motion"] = _ridge_r2(D, {s: pairs[s][1] for s in pairs})
    return out


def main(argv=None) -> int:
    p = OneLineParser(prog="python -m learn.probe", description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default=None)
    p.add_argument("--max-frames", type=int, default=None, help="frames per split, evenly spaced")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    if args.max_frames is not None and args.max_frames < 2:
        p.error(f"argument --max-frames: must be >= 2, got {args.max_frames}")
    return run_guarded("learn.probe",
                       lambda: print(json.dumps(probe(args.data, args.max_frames), sort_keys=True)))


if __name__ == "__main__":
    sys.exit(main())
