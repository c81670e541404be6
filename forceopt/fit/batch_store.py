"""On-disk state of a resumable batch: one atomic record per item, failures, merged pseudo-labels.

Layout under the batch's ``out_dir``::

    items/<item>.json         an item's finished record (:class:`ItemResult` + fingerprint), the proof
                              that the item is done; written last, atomically
    items/<item>.error.json   why the item's last attempt failed (:class:`ItemFailure`)
    failures.json             every failure of the last run, for people and scripts
    pseudo_labels_<split>.json  the split's merged pseudo-labels, authors' format
                              {"t0__t1__...__tT-1": [T-1][5][3]}, N, world frame, written by
                              forceopt.data.pseudo_labels.write_pseudo_labels (atomic too)
    summary.json              counts and timings of the last run

Every file is written through :mod:`forceopt.data.fileio` (canonical JSON, a hidden temporary file in
the same folder moved into place with ``os.replace``), so a reader sees the old file or the new one,
never half of one — even after a SIGKILL; the temp name carries host and pid, so a later run deletes
the leftovers of killed writers, and only those (:meth:`BatchStore.clean_stale_temps`). A record that does not parse, does not validate, or was made with another configuration
fingerprint counts as absent and its item is redone.

``<item>`` is the item id made safe for a file name (reversible: unsafe characters become ``~XX``).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from forceopt.data.fileio import atomic_write_json, clean_stale_temps
from forceopt.data.pseudo_labels import SEPARATOR, write_pseudo_label_verdicts, write_pseudo_labels
from forceopt.errors import ForceoptError

ITEM_FORMAT = "forceopt.batch.item/1"
FAILURE_FORMAT = "forceopt.batch.failure/1"
_SAFE = re.compile(r"[A-Za-z0-9._-]")


@dataclass(frozen=True)
class ItemResult:
    """What a batch keeps of one finished item.

    Attributes:
        item_id: the item (sequence) id.
        status: the task's own status word, e.g. the solver's ("converged").
        pseudo_labels: authors' format for this item: key = the clip's T timestamps joined by "__",
            value = (T-1, 5, 3) nested lists of world-frame forces, N.
        metrics: scalar results by name (kp_error_px, seconds, ...), for the summary.
    """

    item_id: str
    status: str
    pseudo_labels: dict[str, list] = field(default_factory=dict)
    metrics: dict[str, float] = field(default_factory=dict)
    verdict: str = ""  # the fit's ok / suspect / failed ("" for tasks without one)


@dataclass(frozen=True)
class ItemFailure:
    """Why an item's last attempt failed: exception type and a one-line reason (traceback kept on disk)."""

    item_id: str
    error_type: str
    reason: str
    traceback: str = ""


def safe_name(item_id: str) -> str:
    """File-name-safe, reversible encoding of an item id (``/`` -> ``~2f``, ...)."""
    if not item_id:
        raise ForceoptError("item id: must be a non-empty string")
    return "".join(c if _SAFE.fullmatch(c) and c != "~" else "".join(f"~{b:02x}" for b in c.encode())
                   for c in item_id)


def check_pseudo_labels(name: str, labels) -> None:
    """Raise unless ``labels`` is the authors' format: "t0__...__tN" -> (N, 5, 3) finite numbers."""
    if not isinstance(labels, dict):
        raise ForceoptError(f"{name}: pseudo-labels must be a mapping, got {type(labels).__name__}")
    for key, value in labels.items():
        n = len(str(key).split(SEPARATOR)) - 1
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise ForceoptError(f"{name}: pseudo-label {key!r} is not a numeric array") from None
        if arr.shape != (n, 5, 3) or not np.isfinite(arr).all():
            raise ForceoptError(f"{name}: pseudo-label {key!r} must be ({n}, 5, 3) finite, got {arr.shape}")


class BatchStore:
    """Reads and writes the files of one batch folder (layout in the module docstring)."""

    def __init__(self, out_dir: Path, fingerprint: str = ""):
        self.out_dir = Path(out_dir)
        self.items_dir = self.out_dir / "items"
        self.fingerprint = fingerprint

    def result_path(self, item_id: str) -> Path:
        return self.items_dir / f"{safe_name(item_id)}.json"

    def error_path(self, item_id: str) -> Path:
        return self.items_dir / f"{safe_name(item_id)}.error.json"

    # ------------------------------------------------------------------ items
    def write_result(self, result: ItemResult) -> None:
        """Record ``result`` as finished (atomically) and drop the item's old failure record."""
        check_pseudo_labels(f"item {result.item_id}", result.pseudo_labels)
        atomic_write_json(self.result_path(result.item_id), {
            "format": ITEM_FORMAT, "item_id": result.item_id, "fingerprint": self.fingerprint,
            "status": result.status, "metrics": {k: float(v) for k, v in result.metrics.items()},
            "pseudo_labels": result.pseudo_labels, "verdict": result.verdict,
        })
        self.error_path(result.item_id).unlink(missing_ok=True)

    def read_result(self, item_id: str) -> ItemResult | None:
        """The item's finished record, or None if absent, corrupt, invalid or of another fingerprint."""
        try:
            d = json.loads(self.result_path(item_id).read_text(encoding="utf-8"))
            if (d.get("format") != ITEM_FORMAT or d.get("item_id") != item_id
                    or d.get("fingerprint") != self.fingerprint):
                return None
            check_pseudo_labels(item_id, d["pseudo_labels"])
            metrics = {str(k): float(v) for k, v in d["metrics"].items()}
            return ItemResult(item_id, str(d["status"]), d["pseudo_labels"], metrics, str(d.get("verdict", "")))
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            return None  # ForceoptError is a ValueError: an invalid record is redone like a torn one

    def is_stale(self, item_id: str) -> bool:
        """The item has a finished record, but of another configuration fingerprint."""
        try:
            d = json.loads(self.result_path(item_id).read_text(encoding="utf-8"))
            return d.get("format") == ITEM_FORMAT and d.get("fingerprint") != self.fingerprint
        except (OSError, ValueError, AttributeError):
            return False

    def write_failure(self, failure: ItemFailure) -> None:
        atomic_write_json(self.error_path(failure.item_id), {
            "format": FAILURE_FORMAT, "item_id": failure.item_id, "error_type": failure.error_type,
            "reason": failure.reason, "traceback": failure.traceback,
        })

    def read_failure(self, item_id: str) -> ItemFailure | None:
        try:
            d = json.loads(self.error_path(item_id).read_text(encoding="utf-8"))
            if d.get("format") != FAILURE_FORMAT or d.get("item_id") != item_id:
                return None
            return ItemFailure(item_id, str(d["error_type"]), str(d["reason"]), str(d.get("traceback", "")))
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            return None

    def clean_stale_temps(self) -> int:
        """Remove the temp files that writers on this host left in the batch's folders when they died
        (:func:`forceopt.data.fileio.clean_stale_temps`); returns how many."""
        if not self.items_dir.exists():
            return 0
        return clean_stale_temps(self.items_dir) + clean_stale_temps(self.out_dir)

    # ------------------------------------------------------------------ split-level files
    def merged_path(self, split: str) -> Path:
        return self.out_dir / f"pseudo_labels_{split}.json"

    def write_merged(self, split: str, results: list[ItemResult]) -> Path:
        """Merge the items' pseudo-labels into one authors'-format file, atomically.

        Raises ForceoptError if two items give different forces for the same clip key.
        """
        merged: dict[str, list] = {}
        owner: dict[str, str] = {}
        for r in sorted(results, key=lambda r: r.item_id):
            for key, value in r.pseudo_labels.items():
                if key in merged and not np.array_equal(np.asarray(merged[key]), np.asarray(value)):
                    raise ForceoptError(f"pseudo-labels: items {owner[key]!r} and {r.item_id!r} disagree on "
                                        f"clip {key!r}")
                merged[key], owner[key] = value, r.item_id
        path = self.merged_path(split)
        verdicts = {k: r.verdict for r in results for k in r.pseudo_labels if r.verdict}
        # the verdicts beside the labels (the authors' format has no room for them): learn filters on them
        write_pseudo_label_verdicts(path, {k: verdicts[k] for k in sorted(merged) if k in verdicts})
        write_pseudo_labels(path, {tuple(k.split(SEPARATOR)): np.asarray(v) for k, v in merged.items()})
        return path

    def write_failures(self, failures: list[ItemFailure]) -> Path:
        path = self.out_dir / "failures.json"
        atomic_write_json(path, [{"item_id": f.item_id, "error_type": f.error_type, "reason": f.reason}
                                 for f in failures])
        return path
