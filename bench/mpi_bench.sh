#!/usr/bin/env bash
# Strong scaling of `mvis prep` and `mvis render` over MPI ranks (issue 22)
# on one machine: 1 rank x 1 thread, 2 ranks x 1 thread (mpirun) and 1 rank
# x 2 threads on the same store of random atoms (prep: tetra+surface,
# --alpha auto; render: volume-surface at SIZE, sort-last over the ranks).
# Medians of RUNS runs; every prep run starts from the same unprepped
# store; the render runs check that every case wrote the same PNG bytes.
# Also prints the per-brick inputs of the weak-scaling model in
# bench/RESULTS.md (seconds per brick and per atom, halo points per brick).
#
# Usage: bench/mpi_bench.sh [--atoms N] [--runs N] [--brick-atoms B]
#                           [--only prep|render] [--size WxH]
# Writes bench/results/mpi.csv; MVIS_BIN=build/ci/tools/mvis skips the build.
set -euo pipefail
cd "$(dirname "$0")/.."

ATOMS=4000000
RUNS=3
BRICK=262144
ONLY=both
SIZE=1280x960
while [ $# -gt 0 ]; do
  case "$1" in
    --atoms) ATOMS="$2"; shift 2 ;;
    --runs) RUNS="$2"; shift 2 ;;
    --brick-atoms) BRICK="$2"; shift 2 ;;
    --only) ONLY="$2"; shift 2 ;;
    --size) SIZE="$2"; shift 2 ;;
    *) echo "usage: bench/mpi_bench.sh [--atoms N] [--runs N] [--brick-atoms B] [--only prep|render] [--size WxH]" >&2
       exit 1 ;;
  esac
done

source bench/common.sh
bench_setup mpi "case,atoms,run,seconds,peak_rss_kb"
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1

$MVIS -q gen random --atoms "$ATOMS" -o "$WORK/r.h5" --force
$MVIS -q import "$WORK/r.h5" -o "$WORK/fresh.h5" --brick-atoms "$BRICK" --force

# prep_case LABEL COMMAND...: RUNS preps of a fresh copy of the store
prep_case() {
  local label="$1"; shift
  for r in $(seq "$RUNS"); do
    rm -rf "$WORK/s.h5" "$WORK/s.h5.d" "$WORK/s.h5.prep"
    cp "$WORK/fresh.h5" "$WORK/s.h5"
    timed_run "$@" "$WORK/s.h5" --no-defects --json
    echo "$label,$ATOMS,$r,$T,$RSS" >> "$CSV"
    echo "$label run $r: $T s, peak RSS $((RSS / 1024)) MiB"
    cp "$WORK/out.txt" "$WORK/$label.json"
  done
}

# medians LABEL...: the median, min and max of each case and the speed-ups
medians() {
  /usr/bin/python3 - "$CSV" "$@" <<'PY'
import csv, statistics, sys
rows = list(csv.DictReader(open(sys.argv[1])))
med = {}
for case in sys.argv[2:]:
    t = sorted(float(r["seconds"]) for r in rows if r["case"] == case)
    med[case] = statistics.median(t)
    print(f"{case}: median {med[case]:.2f} s (min {t[0]:.2f}, max {t[-1]:.2f}) over {len(t)} runs")
a, b, c = sys.argv[2:5]
print(f"speed-up 2 ranks x 1 thread: {med[a] / med[b]:.2f}; 1 rank x 2 threads: {med[a] / med[c]:.2f}")
PY
}

if [ "$ONLY" != render ]; then
prep_case np1-t1 $MVIS --threads 1 prep
prep_case np2-t1 mpirun --oversubscribe -np 2 $MVIS --threads 1 prep
prep_case np1-t2 $MVIS --threads 2 prep
medians np1-t1 np2-t1 np1-t2

/usr/bin/python3 - "$WORK/np1-t1.json" "$ATOMS" <<'PY'
import json, sys
j = json.load(open(sys.argv[1]))["tetra_surface"]
ts = j["task_seconds"]
per_brick = (ts["load"] + ts["delaunay"] + ts["cells_surface"] + ts["write"]) / j["bricks"]
print(f"model inputs (1 thread): {j['bricks']} bricks, {per_brick:.3f} s per brick, "
      f"{1e6 * per_brick * j['bricks'] / int(sys.argv[2]):.2f} us per atom; sample "
      f"{j['seconds']['sample']:.2f} s, merge {j['seconds']['merge']:.2f} s")
PY
fi

[ "$ONLY" = prep ] && exit 0
# render: the prepped store (the last prep run's, or one prep here)
if [ ! -e "$WORK/s.h5.d/mesh.h5" ] || [ "$ONLY" = render ]; then
  rm -rf "$WORK/s.h5" "$WORK/s.h5.d" "$WORK/s.h5.prep"
  cp "$WORK/fresh.h5" "$WORK/s.h5"
  $MVIS -q prep "$WORK/s.h5" --no-defects
fi
# render_case LABEL RUN COMMAND...: one render of the store, whole command
# (seconds) and the renderer's frame time (rank 0's)
render_case() {
  local label="$1" r="$2"; shift 2
  timed_run "$@" render "$WORK/s.h5" -o "$WORK/$label.png" --size "$SIZE" --force
  echo "render-$label,$ATOMS,$r,$T,$RSS" >> "$CSV"
  echo "render $label run $r: $T s (frame $FRAME s), peak RSS $((RSS / 1024)) MiB, load $(cut -d' ' -f1 /proc/loadavg)"
}
# the cases interleaved run by run, so a change of load hits all three
for r in $(seq "$RUNS"); do
  render_case np1-t1 "$r" $MVIS --threads 1
  render_case np2-t1 "$r" mpirun --oversubscribe -np 2 $MVIS --threads 1
  render_case np1-t2 "$r" $MVIS --threads 2
done
medians render-np1-t1 render-np2-t1 render-np1-t2
for c in np2-t1 np1-t2; do
  cmp -s "$WORK/np1-t1.png" "$WORK/$c.png" && echo "render $c: same PNG bytes as np1-t1" ||
    { echo "render $c: PNG differs from np1-t1" >&2; exit 1; }
done
