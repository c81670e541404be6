#!/bin/bash
# Render the notebooks to HTML from a preset's committed tables (they read results, never train):
#   notebooks/render.sh standard   -> results/learn/notebooks_standard/*.html  (reads results/learn/)
#   notebooks/render.sh tiny       -> results/learn/notebooks_tiny/*.html      (reads results/learn/tiny/)
# LEARN_RESULTS=DIR renders another sweep's tables instead. Runs from any working directory.
set -e
cd "$(dirname "$0")/.."
preset=${1:-tiny}
out=results/learn/notebooks_$preset
mkdir -p "$out"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for nb in generalization few_shot robustness; do
  jupytext --to ipynb --output "$tmp/$nb.ipynb" "notebooks/$nb.py" > /dev/null
  LEARN_PRESET=$preset jupyter nbconvert --execute --to html --output "$nb" --output-dir "$out" "$tmp/$nb.ipynb"
done
