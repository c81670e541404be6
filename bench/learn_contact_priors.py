"""The contact priors of the joint model on a split, against the true contacts (no learning): the train
split's per-object mean contacts (the mean-CP baseline) and the contacts fitted to the annotated
fingertips of each clip's first three frames (``--contact-prior fingertips``), the mean where a finger is
not seen there. Prints one JSON object (CP errors in m, mean over clips of the mean over fingers).

    python bench/learn_contact_priors.py --data runs/data/synth_large --split test
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from forceopt.cli.guard import run_guarded
from learn.config import DataConfig
from learn.data import FINGERTIP_CONTACT_FRAMES, ClipDataset
from learn.baselines import train_mean_contacts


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
        mean_err, tip_err, seen = [], [], []
        for i in range(len(ds)):
            item, s = ds[i], ds.sequences[ds.items[i][0]]
            tips = item["fingertip_contacts"].numpy()
            found = np.isfinite(tips).all(-1)
            prior = np.where(found[:, None], tips, means[s.object.name])
            mean_err.append(np.linalg.norm(means[s.object.name] - s.contacts, axis=-1).mean())
            tip_err.append(np.linalg.norm(prior - s.contacts, axis=-1).mean())
            seen.append(found.mean())
        print(json.dumps({"split": args.split, "clips": len(ds), "frames": FINGERTIP_CONTACT_FRAMES,
                          "cp_mean_contacts_m": float(np.mean(mean_err)),
                          "cp_fingertip_prior_m": float(np.mean(tip_err)),
                          "ratio": float(np.mean(tip_err) / np.mean(mean_err)),
                          "fingers_seen": float(np.mean(seen))}, sort_keys=True))
        return 0

    return run_guarded("bench/learn_contact_priors.py", body)


if __name__ == "__main__":
    sys.exit(main())
