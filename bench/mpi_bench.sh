#!/usr/bin/env bash
# Strong scaling of `mvis prep` over MPI ranks (issue 22) on one machine:
# 1 rank x 1 thread, 2 ranks x 1 thread (mpirun) and 1 rank x 2 threads on
# the same store of random atoms (tetra+surface, --alpha auto). Medians of
# RUNS runs; every run starts from the same unprepped store. Also prints
# the per-brick inputs of the weak-scaling model in bench/RESULTS.md
# (seconds per brick and per atom, halo points per brick).
#
# Usage: bench/mpi_bench.sh [--atoms N] [--runs N] [--brick-atoms B]
# Writes bench/results/mpi.csv; MVIS_BIN=build/ci/tools/mvis skips the build.
set -euo pipefail
cd "$(dirname "$0")/.."

ATOMS=4000000
RUNS=3
BRICK=262144
while [ $# -gt 0 ]; do
  case "$1" in
    --atoms) ATOMS="$2"; shift 2 ;;
    --runs) RUNS="$2"; shift 2 ;;
    --brick-atoms) BRICK="$2"; shift 2 ;;
    *) echo "usage: bench/mpi_bench.sh [--atoms N] [--runs N] [--brick-atoms B]" >&2; exit 1 ;;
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

prep_case np1-t1 $MVIS --threads 1 prep
prep_case np2-t1 mpirun --oversubscribe -np 2 $MVIS --threads 1 prep
prep_case np1-t2 $MVIS --threads 2 prep

/usr/bin/python3 - "$CSV" "$WORK/np1-t1.json" "$ATOMS" <<'PY'
import csv, json, statistics, sys
rows = list(csv.DictReader(open(sys.argv[1])))
med = {}
for case in ("np1-t1", "np2-t1", "np1-t2"):
    t = sorted(float(r["seconds"]) for r in rows if r["case"] == case)
    med[case] = statistics.median(t)
    print(f"{case}: median {med[case]:.2f} s (min {t[0]:.2f}, max {t[-1]:.2f}) over {len(t)} runs")
print(f"speed-up 2 ranks x 1 thread: {med['np1-t1'] / med['np2-t1']:.2f}; "
      f"1 rank x 2 threads: {med['np1-t1'] / med['np1-t2']:.2f}")
j = json.load(open(sys.argv[2]))["tetra_surface"]
ts = j["task_seconds"]
per_brick = (ts["load"] + ts["delaunay"] + ts["cells_surface"] + ts["write"]) / j["bricks"]
print(f"model inputs (1 thread): {j['bricks']} bricks, {per_brick:.3f} s per brick, "
      f"{1e6 * per_brick * j['bricks'] / int(sys.argv[3]):.2f} us per atom; sample "
      f"{j['seconds']['sample']:.2f} s, merge {j['seconds']['merge']:.2f} s")
PY
