#!/usr/bin/env bash
# The five recipes at their defaults (the cpu preset unless flags say otherwise), trained one after
# another, then their final evaluations side by side (recipes/compare_runs.py, Markdown).
#
#   bash benchmarks/ablations.sh OUT [training flags for every recipe...]
#   bash benchmarks/ablations.sh runs/ablations --run.seed 1
#
# About 5 x 12 minutes on 2 CPU cores. OUT/<recipe>/ holds each run; OUT/table.md the comparison.
set -euo pipefail
out=${1:?usage: ablations.sh OUT [flags...]}
shift
py=${PYTHON:-python}
here=$(cd "$(dirname "$0")/.." && pwd)
recipes=(train_full ablate_selfattn ablate_cnn_histenc ablate_no_fall_recovery train_mlp_baseline)
for r in "${recipes[@]}"; do
  if [[ -f "$out/$r/evaluation.json" ]]; then
    echo "== $r: done before ($out/$r), kept"
    continue
  fi
  echo "== $r"
  "$py" "$here/recipes/$r.py" --run-dir "$out/$r" --run.progress false "$@"
done
"$py" "$here/recipes/compare_runs.py" "${recipes[@]/#/$out/}" --names "${recipes[@]}" --out "$out/table.md"
