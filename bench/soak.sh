#!/bin/sh
# Soak: FRAMES frames (default 100 000) at FPS (default 400) through the
# real pipeline; every 20 s, each stage's resident memory and open
# descriptors, and the pipeline's shared-memory files, go to
# bench/out/soak.samples; the run's report to bench/out/soak.json.
# Usage: bench/soak.sh [FRAMES] [FPS]   (after cargo build --release --workspace --bins)
set -eu
FRAMES=${1:-100000}
FPS=${2:-400}
cd "$(dirname "$0")/.."
mkdir -p bench/out
BIN=target/release/skelstream
PREFIX=soak$$_
: > bench/out/soak.samples
$BIN run --frames "$FRAMES" --fps "$FPS" --pipeline soak$$ --ipc-prefix "$PREFIX" -q --report bench/out/soak.json &
L=$!
sleep 5
while kill -0 $L 2>/dev/null; do
  line="$(date +%s)"
  for p in $(cat /proc/$L/task/$L/children 2>/dev/null); do
    line="$line $(awk '/VmRSS/{print $2}' /proc/$p/status 2>/dev/null)kB/$(ls /proc/$p/fd 2>/dev/null | wc -l)fd"
  done
  echo "$line shm=$(ls /dev/shm | grep -c "$PREFIX" || true)" >> bench/out/soak.samples
  sleep 20
done
wait $L
echo "samples (time, per stage RSS/descriptors, shm files):"
cat bench/out/soak.samples
echo "left in /dev/shm: $(ls /dev/shm | grep -c "$PREFIX" || true) (iceoryx2's node counter is 1)"
