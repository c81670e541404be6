"""DatasetForce I/O speed and size at the paper's scale: ``python -m forceopt.bench.dataset_io``.

Writes a dataset of random recordings shaped like the paper's (8 objects, 111/32/31 recordings,
75 frames each ≈ 13k frames; no images), then opens it, lists and loads every 10-frame sequence.
Prints one JSON object: seconds for write / open / load-all, counts, and megabytes on disk.
"""

from __future__ import annotations

import datetime as dt
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from forceopt.data.datasetforce import DatasetForce, image_path, timestamps_at_fps, write_dataset
from forceopt.data.recording import Recording
from forceopt.geometry.rotations import random_unitquat
from forceopt.objects.rigid import RigidObject


def _recordings(seed: int, n_recordings: int, n_frames: int, n_objects: int):
    gen = np.random.default_rng(seed)
    objects = {}
    for i in range(n_objects):
        mesh = trimesh.creation.box(extents=[0.08, 0.12, 0.2])
        mesh.apply_translation([0.01 * i, 0.0, 0.02])
        objects[f"object_{i}"] = RigidObject.from_mesh(f"object_{i}", mesh, 0.5)
    recs = []
    for c in range(n_recordings):
        name = f"object_{c % n_objects}"
        split = "train" if c < 0.64 * n_recordings else ("val" if c < 0.82 * n_recordings else "test")
        ts = timestamps_at_fps(dt.datetime(2019, 1, 1) + dt.timedelta(minutes=c), n_frames, 30)
        kp = gen.uniform(0, 1900, (n_frames, 10, 2))
        vis = gen.random((n_frames, 10)) > 0.2
        kp[~vis] = np.nan
        poses = np.concatenate([gen.normal([0, 0, 0.8], 0.1, (n_frames, 3)), random_unitquat(n_frames, gen)], 1)
        recs.append(Recording(name, c, split, 30, ts, tuple(image_path(name, c, t) for t in ts), kp, vis, poses,
                              gen.normal(0, 0.03, (5, 3)), gen.normal(size=(n_frames, 13)),
                              gen.normal(size=(n_frames - 1, 5, 3)), gen.uniform(0, 1900, (n_frames, 5, 2))))
    return recs, objects


def run(seed: int = 0, n_recordings: int = 174, n_frames: int = 75, n_objects: int = 8) -> dict:
    recs, objects = _recordings(seed, n_recordings, n_frames, n_objects)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        t = time.perf_counter()
        write_dataset(root, recs, objects)
        t_write = time.perf_counter() - t
        t = time.perf_counter()
        ds = DatasetForce(root)
        t_open = time.perf_counter() - t
        ids = ds.sequence_ids()
        t = time.perf_counter()
        for sid in ids:
            ds.load(sid)
        t_load = time.perf_counter() - t
        size = sum(p.stat().st_size for p in root.rglob("*") if p.is_file())
    frames = n_recordings * n_frames
    return {"frames": frames, "recordings": n_recordings, "sequences": len(ids), "write_s": round(t_write, 3),
            "open_s": round(t_open, 3), "load_all_s": round(t_load, 3),
            "load_ms_per_sequence": round(1e3 * t_load / max(1, len(ids)), 3),
            "disk_mb": round(size / 2**20, 2)}


if __name__ == "__main__":
    json.dump(run(), sys.stdout)
    print()
