"""Derive a noisier copy of a synthetic dataset: seeded Gaussian noise (σ px per coordinate) added to
every usable keypoint annotation, nothing else changed (drops, outliers, poses, contacts, ground truth
stay). For a dataset generated with ``noise_px=0`` this has the generator's own distribution
(:func:`forceopt.data.synth.annotate.add_noise` adds the same Gaussian to the same points) at a small
fraction of the cost of regenerating the motions, which a shared 2-core machine could not afford.

    python bench/derive_noise.py SRC DST --noise-px 3 --seed 1
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np


def derive(src: Path, dst: Path, noise_px: float, seed: int) -> Path:
    from forceopt.data.default import COMPLETE_MARKER
    from forceopt.data.fileio import atomic_write_json

    tmp = dst.parent / f".{dst.name}.derive"
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(src, tmp)
    rng = np.random.default_rng(seed)
    for path in sorted((tmp / "annotations").glob("time_to_keypoint_fps_*.json")):
        data = json.loads(path.read_text())
        for obj in sorted(data):
            for t in sorted(data[obj]):
                for k in sorted(data[obj][t], key=int):
                    p = data[obj][t][k]
                    dx, dy = rng.normal(0.0, noise_px, 2)  # drawn for every point: a fixed stream
                    if p.get("label", 99) <= 2 and p.get("x") is not None:
                        p["x"], p["y"] = float(p["x"] + dx), float(p["y"] + dy)
        atomic_write_json(path, data)
    # provenance beside the generator's config (which the reader checks strictly)
    atomic_write_json(tmp / "synthetic" / "derived.json", {"from": str(src), "added_noise_px": noise_px, "seed": seed})
    (tmp / COMPLETE_MARKER).write_text("")
    shutil.rmtree(dst, ignore_errors=True)
    tmp.rename(dst)
    return dst


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("src", type=Path)
    p.add_argument("dst", type=Path)
    p.add_argument("--noise-px", type=float, required=True)
    p.add_argument("--seed", type=int, default=1)
    a = p.parse_args(argv)
    print(derive(a.src, a.dst, a.noise_px, a.seed))
    return 0


if __name__ == "__main__":
    sys.exit(main())
