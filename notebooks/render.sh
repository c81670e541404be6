#!/bin/bash
# Render the notebooks to HTML for a preset's finished runs (no training):
#   notebooks/render.sh standard   -> results/learn/notebooks_standard/*.html
# The notebooks execute with the repository root as working directory (they import notebooks/_common.py).
set -e
preset=${1:-tiny}
out=results/learn/notebooks_$preset
mkdir -p "$out"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp" .nbrender_*.ipynb' EXIT
python -m learn.experiments --preset "$preset" --tables-only --results "$tmp/results" --no-progress > /dev/null
for nb in generalization few_shot robustness; do
  jupytext --to ipynb --output ".nbrender_$nb.ipynb" "notebooks/$nb.py" > /dev/null
  LEARN_PRESET=$preset LEARN_RESULTS=$tmp/results LEARN_TRAIN=0 \
    jupyter nbconvert --execute --to html --output "$nb" --output-dir "$out" ".nbrender_$nb.ipynb"
done
