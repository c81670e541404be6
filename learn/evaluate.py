"""Evaluate a checkpoint: ``python -m learn.evaluate --checkpoint C --split test [--init-noise DEG,M
--seeds 5] --json`` prints one JSON object (the model's metrics per object and overall, beside the
baselines: zero force, static hold, pseudo-label replay, mean contact points).

``--init-noise DEG,M`` (Fig. 8): the initial state given to the network *and* the simulator is rotated by
exactly DEG degrees about a uniform random axis and moved by exactly M metres in a uniform random
direction, per clip, for each of ``--seeds`` seeds; the output holds mean ± sd over seeds.
"""

from __future__ import annotations

import json
import sys

import numpy as np

from forceopt.cli.guard import OneLineParser, run_guarded
from forceopt.errors import ForceoptError
from learn.evaluation import evaluate_baselines, evaluate_model


def parse_init_noise(text: str) -> tuple[float, float]:
    """``DEG,M`` as two finite numbers >= 0 (a rotation in degrees, a translation in metres)."""
    try:
        deg, met = (float(x) for x in text.split(","))
    except ValueError:
        raise ForceoptError(f"--init-noise: expected DEG,M (e.g. 5,0.01), got {text!r}") from None
    if not (np.isfinite(deg) and np.isfinite(met) and deg >= 0 and met >= 0):
        raise ForceoptError(f"--init-noise: DEG and M must be finite and >= 0, got {text!r}")
    return deg, met


def main(argv=None) -> int:
    p = OneLineParser(prog="python -m learn.evaluate", description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", required=True, help="a ckpt_*.pt file or a run directory (uses ckpt_best.pt)")
    p.add_argument("--split", default="test", choices=("train", "val", "test"))
    p.add_argument("--data", default=None, help="dataset root (default: the one the run was trained on)")
    p.add_argument("--init-noise", default=None, help="DEG,M: rotate/translate the initial state")
    p.add_argument("--seeds", type=int, default=5, help="with --init-noise: draws of the noise, >= 1")
    p.add_argument("--no-baselines", action="store_true")
    p.add_argument("--json", action="store_true", help="print one JSON object (default: also one)")
    args = p.parse_args(argv)

    def body() -> int:
        if args.seeds < 1:  # checked first: no draw has no mean to report
            raise ForceoptError(f"--seeds: must be >= 1, got {args.seeds}")
        noise = parse_init_noise(args.init_noise) if args.init_noise else None
        from learn.training import load_for_evaluation  # torch and the data stack: after the flags

        ctx = load_for_evaluation(args.checkpoint, args.data, args.split)
        result = {"checkpoint": str(ctx.checkpoint), "split": args.split, "mode": ctx.config.mode}
        if noise is not None:
            deg, met = noise
            runs = [evaluate_model(ctx.model, ctx.dataset, ctx.table, ctx.backbone, ctx.sim, ctx.camera,
                                   init_noise=(deg, met), seed=s)[0]["overall"] for s in range(args.seeds)]
            keys = [k for k in runs[0] if k != "n_clips"]
            result["init_noise"] = {"degrees": deg, "metres": met, "seeds": args.seeds,
                                    "mean": {k: float(np.mean([r[k] for r in runs])) for k in keys},
                                    "sd": {k: float(np.std([r[k] for r in runs])) for k in keys}}
        else:
            summary, dropped = evaluate_model(ctx.model, ctx.dataset, ctx.table, ctx.backbone, ctx.sim, ctx.camera)
            result.update(model=summary, dropped_nonfinite=dropped)
            if not args.no_baselines:
                result["baselines"] = evaluate_baselines(ctx.dataset, ctx.sim, ctx.camera, ctx.train_contacts)
        print(json.dumps(result, sort_keys=True))
        return 0

    return run_guarded("learn.evaluate", body)


if __name__ == "__main__":
    sys.exit(main())
