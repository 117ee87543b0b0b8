#!/bin/bash
# The default preset as `make dataset` makes it, each command timed, the load average between them:
#   bash tools/dataset_build.sh > results/dataset-build-default.txt
# ROOT (the checkout to run, default: this one), VENV (default: ROOT/.venv) and DATA (default:
# ROOT/data/default) may be set; from a clean checkout, so that the shards' provenance names a commit.
set -euo pipefail
ROOT=${ROOT:-$(cd "$(dirname "$0")/.." && pwd)}
VENV=${VENV:-$ROOT/.venv}
DATA=${DATA:-$ROOT/data/default}
cd "$ROOT"
export MUJOCO_GL=egl LP_NUM_THREADS=1 PYTHONPATH=$ROOT
load() { cut -d' ' -f1-3 /proc/loadavg; }
quiet() { tr '\r' '\n' | grep -v '/s\]$' | grep -v '^ *[0-9]*%|' || true; }
rm -rf "$DATA"
echo "revision $(git rev-parse HEAD), $(date -u '+%Y-%m-%d %H:%M UTC'), $(nproc) cores, load $(load)"
echo "\$ bila-sim generate --out data/default --episodes 8000 --config default --workers 2 --seed 0"
/usr/bin/time -f "generate: %e s wall" "$VENV/bin/bila-sim" generate --out "$DATA" --episodes 8000 \
    --config default --workers 2 --seed 0 2>&1 | quiet
echo "load $(load)"
echo "\$ bila-sim futures data/default --workers 2"
/usr/bin/time -f "futures: %e s wall" "$VENV/bin/bila-sim" futures "$DATA" --workers 2 2>&1 | quiet
echo "load $(load), $(date -u '+%Y-%m-%d %H:%M UTC')"
echo "\$ bila-sim validate data/default --independent"
"$VENV/bin/bila-sim" validate "$DATA" --independent 2>&1 | quiet
echo "done $(date -u '+%Y-%m-%d %H:%M UTC')"
