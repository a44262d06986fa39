#!/usr/bin/env bash
# One prepared check of the GPU path on a machine with one CUDA GPU, Python 3.12 and a CUDA torch
# 2.11, but without torchrl, tensordict, mujoco, mujoco-warp or warp-lang, and without network.
#
#   bash benchmarks/fetch_device_wheels.sh          # first, on a machine with PyPI: .device_wheels/
#   bash benchmarks/device_check.sh OUT_DIR          # then, on the GPU machine (~8 min)
#
# Steps (each under its own time limit, all within ~8 minutes):
#   1. reassemble the wheel parts from .device_wheels/batch-*/, check them (sha256), install offline
#   2. versions and devices            -> OUT_DIR/versions.txt
#   3. the Warp-backend tests on CUDA  -> OUT_DIR/tests_cuda.log   (compiles Warp's CUDA kernels once)
#   4. raw MJWarp vs env throughput    -> OUT_DIR/warp_throughput.{txt,json}  (N = 1024, 4096, 8192)
#   5. the PPO iteration split         -> OUT_DIR/train_throughput.txt       (paper preset, warp)
#   6. a 3-minute paper-preset run     -> OUT_DIR/paper_run/ (learning_curves.png, history.json),
#                                         OUT_DIR/paper_train.log
# A step that fails or runs out of time is recorded in OUT_DIR/status.txt and the next one runs.
# Where each transfer to the GPU machine is capped (64 MiB), bring .device_wheels/batch-01, -02, ...
# one per transfer: they accumulate there, and this script joins the parts of split wheels.
set -uo pipefail
OUT=${1:?usage: bash benchmarks/device_check.sh OUT_DIR}
cd "$(dirname "$0")/.."
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
WHEELS_SRC=${WHEELS_SRC:-.device_wheels}
PY=${PYTHON:-$(command -v python || command -v python3)}  # the interpreter that has the CUDA torch
START=$(date +%s)
BUDGET_S=${BUDGET_S:-470}  # leaves ~10 s of the 8 minutes for the closing lines
STATUS="$OUT/status.txt"
: > "$STATUS"
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1 OMP_NUM_THREADS=${OMP_NUM_THREADS:-4}

left() { echo $((BUDGET_S - ($(date +%s) - START))); }
# run NAME LIMIT_S LOG CMD...: CMD under min(LIMIT_S, time left), SIGTERM then SIGKILL 20 s later
run() {
  local name=$1 limit=$2 log=$3; shift 3
  local l; l=$(left); [ "$limit" -gt "$l" ] && limit=$l
  if [ "$limit" -le 5 ]; then echo "$name: skipped (no time left)" | tee -a "$STATUS"; return; fi
  local t0; t0=$(date +%s)
  echo "== $name (limit ${limit}s)"
  timeout -k 20 "$limit" "$@" > "$log" 2>&1
  local rc=$?
  echo "$name: rc=$rc in $(( $(date +%s) - t0 )) s$([ $rc = 124 ] && echo ' (time limit)')" | tee -a "$STATUS"
  tail -n 15 "$log"
}

# ---------------------------------------------------------------- 1. wheels
WHEELS=$(mktemp -d)
shopt -s nullglob
batches=("$WHEELS_SRC"/batch-*)
if [ ${#batches[@]} -eq 0 ]; then
  echo "no wheels in $WHEELS_SRC/batch-*/: run benchmarks/fetch_device_wheels.sh on a machine with PyPI first" | tee -a "$STATUS"
  exit 2
fi
for b in "${batches[@]}"; do
  for f in "$b"/*.whl; do cp "$f" "$WHEELS/"; done
done
# parts NAME.whl.part-00, -01, ... may sit in different batches: join them in suffix order
for first in "$WHEELS_SRC"/batch-*/*.whl.part-00; do
  name=$(basename "${first%.part-00}")
  parts=$(ls "$WHEELS_SRC"/batch-*/"$name".part-* | awk -F'.part-' '{print $NF" "$0}' | sort -n | cut -d' ' -f2-)
  cat $parts > "$WHEELS/$name"
done
sums=$(realpath "$(ls "$WHEELS_SRC"/batch-*/SHA256SUMS | head -1)")
reqs=$(realpath "$(ls "$WHEELS_SRC"/batch-*/requirements.txt | head -1)")
if ! (cd "$WHEELS" && sha256sum --quiet -c "$sums"); then
  echo "wheels: checksum mismatch or a missing part (see above); fetch them again" | tee -a "$STATUS"
  exit 3
fi
run install 150 "$OUT/install.log" "$PY" -m pip install --no-index --find-links "$WHEELS" -r "$reqs"
rm -rf "$WHEELS"

# ---------------------------------------------------------------- 2. versions
run versions 60 "$OUT/versions.txt" "$PY" - <<'EOF'
import torch, torchrl, tensordict, mujoco, warp as wp, mujoco_warp
print("torch", torch.__version__, "cuda", torch.version.cuda, "| torchrl", torchrl.__version__, "| tensordict",
      tensordict.__version__, "| mujoco", mujoco.__version__, "| mujoco-warp", mujoco_warp.__version__, "| warp", wp.__version__)
print("gpu:", torch.cuda.get_device_name(0) if torch.cuda.is_available() else "none", "| warp cuda:", wp.is_cuda_available(),
      "| driver", wp.get_cuda_driver_version(), "| warp built with CUDA", wp.get_cuda_toolkit_version())
# PyPI's warp-lang 1.20.1 is built with CUDA 13 and needs a driver that runs CUDA 13 (>= 580)
EOF

# ---------------------------------------------------------------- 3. tests on CUDA
run tests_cuda 150 "$OUT/tests_cuda.log" env RGMT_WARP_TEST_DEVICE=cuda "$PY" -m pytest -q -p no:cacheprovider \
  tests/test_sim_warp.py --durations=5

# ---------------------------------------------------------------- 4-5. benchmarks
run warp_throughput 80 "$OUT/warp_throughput.txt" "$PY" benchmarks/warp_throughput.py --device cuda \
  --num-envs 1024 4096 8192 --json "$OUT/warp_throughput.json"
run train_throughput 70 "$OUT/train_throughput.txt" "$PY" benchmarks/train_throughput.py --preset paper \
  --device cuda --iterations 2 --env.sim warp

# ---------------------------------------------------------------- 6. paper-preset training
l=$(( $(left) - 25 ))  # SIGTERM ends it at an iteration boundary; it then writes checkpoint and curves
[ $l -gt 180 ] && l=180
run paper_train "$l" "$OUT/paper_train.log" "$PY" recipes/train_full.py --preset paper --env.sim warp --device cuda \
  --run-dir "$OUT/paper_run" --run.logger none --run.progress false --run.evaluate false --run.checkpoint_every 1000000
rm -rf "$OUT/paper_run/checkpoints"  # large; the curves and history are what come back

echo "== done in $(( $(date +%s) - START )) s; results in $OUT"
cat "$STATUS"
