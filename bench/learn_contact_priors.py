"""The contact priors of the joint model on a split, against the true contacts (no learning): the train
split's per-object mean contacts (the mean-CP baseline) and the contacts fitted to the annotated
fingertips of each clip's first three frames, a finger not seen there taken from the mean contacts or
(``--contact-prior fingertips``) from the train grasp nearest on the fingers seen. Prints one JSON object
(CP errors in m, mean over clips of the mean over fingers).

    python bench/learn_contact_priors.py --data runs/data/synth_large --split test
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from forceopt.cli.guard import run_guarded
from learn.config import DataConfig
from learn.baselines import train_mean_contacts
from learn.data import FINGERTIP_CONTACT_FRAMES, ClipDataset


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="bench/learn_contact_priors.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default=None, help="DatasetForce root (default: the embedded demo data)")
    p.add_argument("--split", default="test")
    args = p.parse_args(argv)

    def body() -> int:
        train = ClipDataset(args.data, "train", DataConfig(), load_frames=False)
        ds = ClipDataset(train.root, args.split, DataConfig(), objects=train.objects, load_frames=False)
        means = train_mean_contacts(train)
        ds.fit_fingertip_contacts()
        tips = [ds[i]["fingertip_contacts"].numpy() for i in range(len(ds))]
        ds.complete_fingertip_contacts(train.grasps())  # what --contact-prior fingertips uses
        completed = [ds[i]["fingertip_contacts"].numpy() for i in range(len(ds))]
        errs = {"mean_contacts": [], "fingertips_else_mean": [], "fingertips_else_nearest_grasp": []}
        seen = []
        for i, (t, c) in enumerate(zip(tips, completed)):
            s = ds.sequences[ds.items[i][0]]
            found = np.isfinite(t).all(-1)
            mean = means[s.object.name]
            for k, pts in zip(errs, (mean, np.where(found[:, None], t, mean), c)):
                errs[k].append(np.linalg.norm(pts - s.contacts, axis=-1).mean())
            seen.append(found.mean())
        base = float(np.mean(errs["mean_contacts"]))
        print(json.dumps({"split": args.split, "clips": len(ds), "frames": FINGERTIP_CONTACT_FRAMES,
                          "fingers_seen": float(np.mean(seen)),
                          "cp_m": {k: float(np.mean(v)) for k, v in errs.items()},
                          "ratio_to_mean_contacts": {k: float(np.mean(v)) / base for k, v in errs.items()}},
                         sort_keys=True))
        return 0

    return run_guarded("bench/learn_contact_priors.py", body)


if __name__ == "__main__":
    sys.exit(main())
