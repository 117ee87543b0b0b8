#!/usr/bin/env bash
# The GPU check, for a machine with an NVIDIA GPU and a CUDA build of torch already installed
# (such machines often have no network). In under 10 minutes it:
#
#   1. finds python and its torch (never replaces it: torch is pinned to the version found), and
#      installs bila's other dependencies that are missing, from wheels brought along
#      (pip --no-index --find-links "$WHEELS") or, without such a folder, from the index;
#   2. runs the GPU tests (pytest -m gpu: tests/model/test_devices.py; skipped without CUDA);
#   3. generates a small dataset, then trains the CAM and NNFCM for a few epochs through the
#      command line with --device cuda and with --device cpu (and on 2 GPUs with NCCL when there
#      are 2), and prints samples/s, seconds per epoch and the speed-up over the CPU
#      (benchmarks/train.py).
#
# Usage (from anywhere; bila runs from this source tree, PYTHONPATH, it is not installed):
#   benchmarks/gpu.sh                                   # python3, or PYTHON=/path/to/python
#   WHEELS=/path/to/wheels benchmarks/gpu.sh            # offline
#   benchmarks/gpu.sh --download-wheels DIR             # beforehand, on a machine with network:
#       fetch the wheels of bila's dependencies (not torch) into DIR; for another platform or
#       Python, pass pip's options, e.g. PIP_PLATFORM_ARGS="--platform manylinux2014_x86_64
#       --python-version 3.11 --only-binary=:all:"
# Settings (environment): PYTHON, WHEELS (default ./wheels), OUT (default out/gpu-check),
# EPISODES (400), EPOCHS (3), BUDGET (seconds for the whole check, 570).
# Everything printed is also written to $OUT/gpu-check.txt.

set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
PYTHON=${PYTHON:-python3}
WHEELS=${WHEELS:-$ROOT/wheels}
OUT=${OUT:-$ROOT/out/gpu-check}
EPISODES=${EPISODES:-400}
EPOCHS=${EPOCHS:-3}
BUDGET=${BUDGET:-570}
START=$SECONDS
export MUJOCO_GL=${MUJOCO_GL:-egl}
export PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}"

# bila's requirements (the package's, the model extra's, pytest), torch left out: one per line.
requirements() {
    "$PYTHON" - "$ROOT/pyproject.toml" <<'EOF'
import re, sys
try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: pip carries a TOML parser
    from pip._vendor import tomli as tomllib
project = tomllib.load(open(sys.argv[1], "rb"))["project"]
extras = project["optional-dependencies"]
wanted = project["dependencies"] + extras["model"] + [r for r in extras["dev"] if r.startswith("pytest")]
print("\n".join(r for r in wanted if re.split(r"[ <>=!~;\[]", r, maxsplit=1)[0].lower() != "torch"))
EOF
}

if [[ "${1:-}" == "--download-wheels" ]]; then
    dest=${2:?usage: benchmarks/gpu.sh --download-wheels DIR}
    mkdir -p "$dest"
    requirements > "$dest/requirements.txt"
    # shellcheck disable=SC2086  # PIP_PLATFORM_ARGS is a list of options
    "$PYTHON" -m pip download --dest "$dest" ${PIP_PLATFORM_ARGS:-} -r "$dest/requirements.txt"
    echo "wheels in $dest; copy the folder beside bila on the GPU machine and run WHEELS=$dest benchmarks/gpu.sh"
    exit 0
fi

mkdir -p "$OUT"
exec > >(tee "$OUT/gpu-check.txt") 2>&1

left() { echo $((BUDGET - (SECONDS - START))); }
step() { echo; echo "== $* ($((SECONDS - START)) s in, $(left) s left)"; }
# run SECONDS CMD...: CMD with at most SECONDS (and never past the whole budget)
run() {
    local limit=$1; shift
    local rest; rest=$(left)
    if (( rest < 20 )); then echo "out of time before: $*"; return 124; fi
    (( limit > rest )) && limit=$rest
    timeout --kill-after=10 "$limit" "$@"
}

step "1. python, torch and the GPU"
command -v "$PYTHON" > /dev/null || { echo "no $PYTHON: set PYTHON=/path/to/the/python/with/torch"; exit 2; }
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || echo "(no nvidia-smi)"
"$PYTHON" - <<'EOF'
import sys
try:
    import torch
except ImportError:
    sys.exit(f"{sys.executable} has no torch: this check uses the CUDA build of torch the machine carries")
print(f"python {sys.version.split()[0]} at {sys.executable}; torch {torch.__version__} (CUDA {torch.version.cuda}) "
      f"at {torch.__file__}")
if torch.version.cuda is None:
    sys.exit("this torch is a CPU-only build: the GPU check needs the CUDA build the machine carries")
if not torch.cuda.is_available():
    sys.exit("torch sees no GPU (check nvidia-smi, the driver and CUDA_VISIBLE_DEVICES)")
major, minor = (int(x) for x in torch.__version__.split("+")[0].split(".")[:2])
if not (2, 11) <= (major, minor) < (2, 15):
    print(f"warning: torch {torch.__version__} is outside bila's range (>=2.11,<2.15); carrying on with it")
for i in range(torch.cuda.device_count()):
    print(f"cuda:{i} {torch.cuda.get_device_name(i)}, bf16 {torch.cuda.is_bf16_supported()}")
EOF

step "2. bila's other dependencies (torch pinned to the one found)"
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
requirements > "$TMP/requirements.txt"
"$PYTHON" -c "import torch; print('torch==' + torch.__version__)" > "$TMP/constraints.txt"
# What is missing or of another version (pip's own packaging, so nothing needs installing for this).
"$PYTHON" - "$TMP/requirements.txt" > "$TMP/missing.txt" <<'EOF'
import sys
from importlib import metadata
try:
    from packaging.requirements import Requirement
except ImportError:
    from pip._vendor.packaging.requirements import Requirement
for line in open(sys.argv[1]):
    req = Requirement(line.strip())
    try:
        ok = req.specifier.contains(metadata.version(req.name), prereleases=True)
    except metadata.PackageNotFoundError:
        ok = False
    if not ok:
        print(line.strip())
EOF
PIP=("$PYTHON" -m pip install --constraint "$TMP/constraints.txt")
if "$PYTHON" -c "import sys; sys.exit(sys.prefix == sys.base_prefix)"; then
    :  # a virtual environment: install into it
elif [[ -n "$(cat "$TMP/missing.txt")" ]]; then
    PIP+=(--user)  # the machine's own python: leave its site-packages alone
fi
if [[ -z "$(cat "$TMP/missing.txt")" ]]; then
    echo "all present"
elif [[ -d "$WHEELS" ]]; then
    echo "installing from $WHEELS: $(tr '\n' ' ' < "$TMP/missing.txt")"
    run 240 "${PIP[@]}" --no-index --find-links "$WHEELS" -r "$TMP/missing.txt"
else
    echo "no wheels folder $WHEELS; installing from the index: $(tr '\n' ' ' < "$TMP/missing.txt")"
    run 240 "${PIP[@]}" -r "$TMP/missing.txt" || {
        echo "could not install them (no network?): bring wheels, see benchmarks/gpu.sh --download-wheels"; exit 2; }
fi
"$PYTHON" -c "import torch; open('$TMP/after.txt', 'w').write(torch.__version__)"
[[ "torch==$(cat "$TMP/after.txt")" == "$(cat "$TMP/constraints.txt")" ]] || { echo "torch changed!"; exit 2; }

step "3. the GPU tests (pytest -m gpu)"
status=0
(cd "$ROOT" && run 240 "$PYTHON" -m pytest -q -m gpu -p no:cacheprovider tests/model/test_devices.py) || status=$?
echo "pytest -m gpu: exit status $status"

step "4. a dataset of $EPISODES episode attempts"
rm -rf "$OUT/data"
run 150 "$PYTHON" -m bila_sim.cli generate --out "$OUT/data" --episodes "$EPISODES" --workers "$(nproc)" --seed 0

step "5. the CAM and NNFCM, $EPOCHS epochs each, on the CPU and on CUDA"
configs=(cpu cuda)
gpus=$("$PYTHON" -c "import torch; print(torch.cuda.device_count())")
(( gpus >= 2 )) && configs+=(nccl2)
run "$(left)" "$PYTHON" "$ROOT/benchmarks/train.py" --data "$OUT/data" --epochs "$EPOCHS" --repeats 1 \
    --configs "${configs[@]}" || status=$?

step "done in $((SECONDS - START)) s; exit status $status (0: the GPU tests and the trainings passed)"
exit $status
