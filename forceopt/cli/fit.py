"""``forceopt fit``: fit one sequence's fingertip forces through the simulator (or a whole split).

    forceopt fit --sequence ID [--data DIR] [--sim casadi|pybullet]
                 [--fit-contacts] [--fit-velocity] [--prior minnorm|smooth|minnorm+smooth] [--mu 0.8]
                 [--out DIR] [--json]
    forceopt fit --split S [--jobs N] [--backend loky|ray|dask] ...   (batch pseudo-labelling)

Exit codes: 0 fitted (converged or stopped at the iteration cap: see ``status``), 1 the solver failed
(recorded in the outputs), 2 a user error (one line on stderr).

The CLI fits with SciPy's least_squares only: IPOPT (``FitConfig(solver="casadi")``) does not reach its
error at the default objective (results/fit_entry_points.md), so it stays a Python-API expert option.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

from forceopt.cli.common import FPS_HELP, OUT_HELP, STRICT_HELP, add_command, flag, open_reader, out_dir
from forceopt.conventions import FORCE_FRAMES
from forceopt.errors import ForceoptError
from forceopt.fit.config import ConeMode, FitConfig, LambdaRule, Prior, RobustLoss, SimModel, Solver

DATA_HELP = "dataset root in the DatasetForce layout (default: the embedded demo dataset)"


@dataclass(frozen=True)
class FitFlags:
    sequence: str = flag("", "sequence id (see `forceopt data list`)")
    data: str = flag("", DATA_HELP)
    # no argparse choices: "casadi" gets the one line of fit_config, which says what to use instead
    solver: str = flag(Solver.SCIPY.value, "optimiser: scipy (least_squares) only; IPOPT is an expert option "
                                           "of the Python API (FitConfig.solver)")
    sim: str = flag("casadi", "dynamics model: the exact CasADi model or FD-PyBullet (the paper's)",
                    choices=[s.value for s in SimModel])
    fit_contacts: bool = flag(False, "also fit the contact points (kept on the mesh surface)")
    fit_velocity: bool = flag(False, "also fit the initial velocity (v0, ω0); not observable with free "
                                     "per-frame forces, so the prior decides it (worse than the data's "
                                     "estimate on the benchmark: forceopt.fit.pipeline)")
    prior: str = flag(FitConfig.prior, "prior that splits the net wrench between fingers",
                      choices=[p.value for p in Prior])
    mu: float = flag(0.8, "friction coefficient")
    w_magnitude: float | None = flag(None, "override: weight of the minimum-norm prior, px²/N² (default: "
                                           "--lambda-magnitude in the sequence's own scales)")
    w_smooth: float | None = flag(None, "override: weight of the smoothness prior, px²/N² (default: "
                                        "--lambda-smooth in the sequence's own scales)")
    lambda_smooth: float = flag(FitConfig.lambda_smooth, "dimensionless smoothness weight: inverse variance "
                                "of a finger's force change per frame in units of the object's weight")
    lambda_magnitude: float = flag(FitConfig.lambda_magnitude, "dimensionless minimum-norm weight (units of "
                                   "the object's weight)")
    no_cone_anchor: bool = flag(False, "in the cone stage, pull the split towards zero (the minimum-norm "
                                       "prior as elsewhere) instead of towards the fit's wrench split "
                                       "inside the cones")
    lambda_rule: str = flag(FitConfig.lambda_rule, "how the smoothness weight is chosen: by the marginal "
                            "likelihood per sequence (evidence; --lambda-smooth seeds it) or fixed at "
                            "--lambda-smooth", choices=[r.value for r in LambdaRule])
    no_refine: bool = flag(False, "skip the refinement stage (outliers against the trajectory, Cauchy loss, "
                                  "the evidence's weight, the cone penalty last)")
    no_rescue: bool = flag(False, "keep a fit that does not explain its annotations instead of refitting it "
                                  "without the clicks their keypoint tracks reject")
    noise_px: float | None = flag(None, "annotation noise σ, px per coordinate (default: estimated per sequence)")
    cone: str = flag("penalty", "least_squares' friction-cone handling", choices=[c.value for c in ConeMode])
    smooth_frame: str = flag(FitConfig.smooth_frame, "frame the smoothness prior compares a finger's forces in "
                             "(body: the object's, at each frame's start)", choices=list(FORCE_FRAMES))
    robust_loss: str = flag("soft_l1", "robust loss of the keypoint errors", choices=[r.value for r in RobustLoss])
    robust_scale_px: float | None = flag(None, "robust loss scale, px (default: max(3σ̂, 5 px))")
    max_iter: int = flag(50, "solver iteration cap")
    warm_max_iter: int | None = flag(None, "iteration cap of each warm-start window (default: --max-iter)")
    out: str = flag("", OUT_HELP.format("runs/fit/<sequence>, or runs/fit/<split> for a batch"))
    json: bool = flag(False, "print one JSON object with the fit's summary on stdout")
    split: str = flag("", "batch: fit every sequence of this split (train|val|test)")
    jobs: int = flag(1, "batch: parallel workers")
    backend: str = flag("loky", "batch: joblib backend", choices=("loky", "ray", "dask"))
    fps: int | None = flag(None, FPS_HELP)
    strict: bool = flag(False, STRICT_HELP)
    limit: int | None = flag(None, "batch: fit only the first N sequences of the split")
    ids: str = flag("", "batch: fit only the sequence ids listed in this file (one per line)")

    def fit_config(self) -> FitConfig:
        if self.solver.lower() == Solver.CASADI.value:
            raise ForceoptError(f"--solver {self.solver}: not a CLI choice (IPOPT misses scipy's error at the default "
                                "objective: results/fit_entry_points.md); use --solver scipy, the default, or "
                                "FitConfig(solver='casadi') from Python")
        if self.solver.lower() != Solver.SCIPY.value:
            raise ForceoptError(f"--solver {self.solver}: unknown; the only choice is scipy (the default)")
        return FitConfig(solver=self.solver, sim=self.sim, prior=self.prior, mu=self.mu,
                         w_magnitude=self.w_magnitude, w_smooth=self.w_smooth,
                         fit_contacts=self.fit_contacts, fit_velocity=self.fit_velocity, cone=self.cone,
                         robust_loss=self.robust_loss, robust_scale_px=self.robust_scale_px,
                         max_iter=self.max_iter, warm_max_iter=self.warm_max_iter,
                         lambda_smooth=self.lambda_smooth, lambda_magnitude=self.lambda_magnitude,
                         noise_px=self.noise_px, lambda_rule=self.lambda_rule, refine=not self.no_refine,
                         rescue=not self.no_rescue, smooth_frame=self.smooth_frame,
                         cone_anchor=not self.no_cone_anchor)


# the package each cluster backend imports (forceopt.fit.batch_backends), to check for before any work
BACKEND_PACKAGES = {"ray": ("ray", "ray"), "dask": ("distributed", "dask[distributed]")}


def _check_backend_installed(backend: str) -> None:
    import importlib.util

    if backend in BACKEND_PACKAGES:
        module, dist = BACKEND_PACKAGES[backend]
        if importlib.util.find_spec(module) is None:
            raise ForceoptError(f"--backend {backend}: {dist} is not installed "
                                "(pip install 'forceopt[cluster]'), or use --backend loky")


def _run_split(f: FitFlags, cfg: FitConfig, root: Path) -> int:
    # The batch hook: the batch engineer's runner over this command's fit_sequence/write_fit_outputs.
    from forceopt.data.fileio import check_output_dir
    from forceopt.fit.batch import run_batch

    _check_backend_installed(f.backend)  # else run_batch has made its folder, lock and items/ by then
    out = check_output_dir(out_dir(f.out, "fit", f.split))  # before any work
    open_reader(root, fps=f.fps, strict=f.strict)  # reports dropped windows once; bad data stops here
    only = None
    if f.ids:
        only = [line.strip() for line in Path(f.ids).read_text(encoding="utf-8").splitlines() if line.strip()]
        if not only:
            raise ForceoptError(f"--ids {f.ids}: the file lists no sequence id")
    summary = run_batch(root, f.split, cfg, out, jobs=f.jobs, backend=f.backend, progress=not f.json,
                        fps=f.fps, strict=f.strict, only=only, limit=f.limit)
    if f.json:
        print(json.dumps(summary.to_json(), sort_keys=True, default=str))
    else:
        print(summary.format(), file=sys.stderr)
    return 0 if not summary.failures else 1


def run_fit(f: FitFlags) -> int:
    from forceopt.data.default import resolve_data_root
    from forceopt.fit import fit_sequence, write_fit_outputs
    from forceopt.fit.outputs import check_fit_output_dir

    cfg = f.fit_config()
    if f.split and f.sequence:
        raise ForceoptError("--sequence and --split: give one of them")
    root = resolve_data_root(f.data or None)
    if f.split:
        return _run_split(f, cfg, root)
    if not f.sequence:
        raise ForceoptError("--sequence: required (ids: `forceopt data list`), or --split for a batch")
    out = check_fit_output_dir(out_dir(f.out, "fit", f.sequence))  # before any work
    ds = open_reader(root, fps=f.fps, strict=f.strict, sequence=f.sequence)  # parses every annotation file
    seq = ds.load(f.sequence)  # unknown ids: one line with close matches
    result = fit_sequence(seq, cfg)
    from forceopt.data.show import clip_media

    write_fit_outputs(result, out, media=clip_media(ds, seq))
    if f.json:
        record = result.summary_dict()
        record["out_dir"] = str(out)
        print(json.dumps(record, sort_keys=True))
    else:
        print(f"{result.sequence}: {result.status}, kp error {result.kp_error_px:.3f} px "
              f"(initialisation {result.kp_error_init_px:.3f} px), {result.timings.total:.2f} s -> {out}",
              file=sys.stderr)
        if not result.net_torque_observable:
            print(f"{result.sequence}: forces in the {result.force_frame} frame: the net force is observable, the net "
                  "torque is not (it depends on the finger split, which the prior sets); no torque uncertainty "
                  "is reported", file=sys.stderr)
    return 1 if result.status == "failed" else 0


def register(subparsers) -> None:
    add_command(subparsers, "fit", FitFlags, run_fit,
                "fit a sequence's fingertip forces through the simulator (pseudo-labels)")
