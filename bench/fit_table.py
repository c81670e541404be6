"""The fit benchmark's table for results/README.md, from the per-clip records (``--jsonl``) of its runs.

    python bench/fit_table.py results/fit_default_vs_fixed_world_standins_clips.jsonl results/fit_default_vs_fixed_world_novel_clips.jsonl

Prints the table, each noisy level's default ÷ floor and ÷ best fixed λ with a bootstrap interval over
clips, and the pooled coverage (:mod:`forceopt.bench.table`). Records of one class and level from
several files are pooled, so give world-frame and body-frame runs separately (their dataset names agree).
"""

from __future__ import annotations

import json
import sys

from forceopt.bench.table import render


def main(argv: list[str]) -> int:
    clips = []
    for path in argv:
        with open(path) as f:
            clips += [json.loads(line) for line in f if line.strip()]
    print(render(clips))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
