#!/usr/bin/env bash
# Download the wheels that benchmarks/device_check.sh installs on a GPU machine without network
# (Linux x86_64, Python 3.12, a CUDA torch 2.11 already installed), on a machine that reaches PyPI.
#
#   bash benchmarks/fetch_device_wheels.sh [DEST]        (DEST default: .device_wheels, git-ignored)
#
# The dependency closure is resolved by pip for that platform against torch 2.11 (a stub wheel:
# torch and its CUDA libraries are left out, the GPU machine has them). Wheels larger than
# PART_MIB (default 58) are split into parts (the warp-lang wheel alone is ~150 MB), and all files
# are packed into DEST/batch-NN/ folders of at most BATCH_MIB (default 60) each, so that each
# folder travels on its own (with the ~2 MB work tree) where a transfer is capped at 64 MiB.
# device_check.sh reassembles the parts and checks every wheel against batch-01/SHA256SUMS.
#
# Versions: torchrl 0.15.0 and tensordict 0.15.7 (what this project runs on) declare
# torch>=2.11.0a0, so torch 2.11 is inside their range (torchrl 0.14 would need tensordict<0.15);
# mujoco-warp 4.0.0 goes with mujoco 4.0.1.
set -euo pipefail
cd "$(dirname "$0")/.."
DEST=${1:-.device_wheels}
PART_MIB=${PART_MIB:-58}
BATCH_MIB=${BATCH_MIB:-60}
PY=${PYTHON:-python}

REQS=(
  "torchrl==0.15.0" "tensordict==0.15.7"
  "mujoco==4.0.1" "mujoco-warp==4.0.0" "warp-lang==1.20.1"
  "gymnasium>=1.0" "numpy>=1.24" "tqdm>=4.60" "joblib>=1.3" "matplotlib>=3.7" "pytest>=8"
)
TARGET=(--only-binary=:all: --python-version 3.12 --implementation cp
        --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64
        --platform manylinux1_x86_64 --platform linux_x86_64)

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
# The GPU machine's torch stands in as a dependency-free stub wheel (local version label, never
# installed), so that the resolver neither downloads torch nor needs its CUDA wheels' metadata.
"$PY" - "$tmp/stub" <<'EOF'
import os, sys, zipfile
d = sys.argv[1]; os.makedirs(d)
name = "torch-2.11.0+devicestub"
with zipfile.ZipFile(os.path.join(d, f"{name}-py3-none-any.whl"), "w") as z:
    z.writestr("torch/__init__.py", "")
    z.writestr(f"{name}.dist-info/METADATA", "Metadata-Version: 2.1\nName: torch\nVersion: 2.11.0+devicestub\n")
    z.writestr(f"{name}.dist-info/WHEEL", "Wheel-Version: 1.0\nGenerator: rgmt\nRoot-Is-Purelib: true\nTag: py3-none-any\n")
    z.writestr(f"{name}.dist-info/RECORD", "")
EOF
echo "resolving for cp312 / manylinux x86_64 against the machine's torch 2.11 ..."
"$PY" -m pip install --quiet --dry-run --ignore-installed --target "$tmp/target" --report "$tmp/report.json" \
  --find-links "$tmp/stub" "${TARGET[@]}" "${REQS[@]}" "torch==2.11.0+devicestub"
"$PY" - "$tmp/report.json" > "$tmp/pins.txt" <<'EOF'
import json, re, sys
skip = re.compile(r"^(torch|triton|nvidia-.*|cuda-.*)$")
for item in json.load(open(sys.argv[1]))["install"]:
    name, version = item["metadata"]["name"], item["metadata"]["version"]
    if not skip.match(name.lower().replace("_", "-")):
        print(f"{name}=={version}")
EOF
echo "$(wc -l < "$tmp/pins.txt") packages (torch and its CUDA libraries excluded):"
tr '\n' ' ' < "$tmp/pins.txt"; echo

rm -rf "$DEST"
mkdir -p "$tmp/wheels"
"$PY" -m pip download --quiet --no-deps "${TARGET[@]}" -d "$tmp/wheels" -r "$tmp/pins.txt"
(cd "$tmp/wheels" && sha256sum *.whl > ../SHA256SUMS)
printf '%s\n' "${REQS[@]}" > "$tmp/requirements.txt"  # what device_check.sh installs (pip keeps
                                                         # installed versions that fit; pins.txt: the closure)

# split the large wheels, then pack files into batches of at most BATCH_MIB
limit=$((PART_MIB * 1024 * 1024))
for f in "$tmp"/wheels/*.whl; do
  if [ "$(stat -c %s "$f")" -gt "$limit" ]; then
    split -b "${PART_MIB}M" -d -a 2 "$f" "$f.part-"
    rm "$f"
  fi
done
"$PY" - "$tmp" "$DEST" "$BATCH_MIB" <<'EOF'
import os, shutil, sys
tmp, dest, cap = sys.argv[1], sys.argv[2], int(sys.argv[3]) * 1024 * 1024
files = sorted(os.listdir(os.path.join(tmp, "wheels")), key=lambda f: -os.path.getsize(os.path.join(tmp, "wheels", f)))
batches = [[os.path.join(tmp, "SHA256SUMS"), os.path.join(tmp, "requirements.txt"), os.path.join(tmp, "pins.txt")]]
sizes = [sum(os.path.getsize(p) for p in batches[0])]
for f in files:  # first fit, largest first
    p = os.path.join(tmp, "wheels", f)
    s = os.path.getsize(p)
    for i, used in enumerate(sizes):
        if used + s <= cap:
            batches[i].append(p); sizes[i] += s
            break
    else:
        batches.append([p]); sizes.append(s)
for i, (b, s) in enumerate(zip(batches, sizes), 1):
    d = os.path.join(dest, f"batch-{i:02d}")
    os.makedirs(d)
    for p in b:
        shutil.move(p, d)
    print(f"{d}: {len(b)} files, {s / 2**20:.1f} MiB")
EOF
echo "done: $(du -sh "$DEST" | cut -f1) in $DEST (git-ignored; never commit it)."
echo "on the GPU machine: bash benchmarks/device_check.sh OUT_DIR   (finds $DEST/batch-*/)"
