#!/usr/bin/env bash
# Peer comparison of the distance maps and skeletons: skelstream against
# OpenCV, SciPy and scikit-image on the same masks, single-threaded, in one run. Installs its own Python
# requirements into bench/.venv. Usage: bench/peers/run.sh [DISTMAP_RUNS [SKELETON_RUNS]]
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root"
venv=bench/.venv
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet -r bench/peers/requirements.txt
fi
cargo build --release --quiet -p skelstream -p skelstream-bench
./target/release/masks bench/out >/dev/null
# One thread for every library: OpenCV is told in the script; these cover
# the BLAS and OpenMP pools that SciPy may use.
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
"$venv/bin/python" bench/peers/distmap_peers.py --skelstream ./target/release/skelstream \
    --masks bench/out --out bench/out/distmap-peers --runs "${1:-200}"
"$venv/bin/python" bench/peers/skeleton_peers.py --skelstream ./target/release/skelstream \
    --masks bench/out --out bench/out/skeleton-peers --runs "${2:-30}"
