#!/usr/bin/env bash
# Strong scaling of `mvis prep` and `mvis render` over MPI ranks (issue 22)
# on one machine: 1 rank x 1 thread, 2 ranks x 1 thread (mpirun) and 1 rank
# x 2 threads on the same store of random atoms (prep: tetra+surface,
# --alpha auto; render: volume-surface at SIZE, sort-last over the ranks).
# Medians of RUNS runs (wall and CPU seconds: user + system of every rank);
# every prep run starts from the same unprepped store; the render and
# import runs are interleaved case by case, run by run (so a change of the
# machine's load hits every case alike) and check that every case wrote
# the same PNG or store bytes. Import: a LAMMPS text dump of ATOMS random
# atoms, parsed in byte-range shares over the ranks. Also prints the
# per-brick inputs of the weak-scaling model in bench/RESULTS.md (seconds
# per brick and per atom, halo points per brick).
#
# Usage: bench/mpi_bench.sh [--atoms N] [--runs N] [--brick-atoms B]
#                           [--only prep|render|import] [--size WxH]
# MVIS_BASE_BIN=PATH (render): also 2 ranks of another build, interleaved
# with the rest (a before/after in the same run).
# Appends to bench/results/mpi.csv, each row with the run's stamp (UTC
# time, commit); MVIS_BIN=build/ci/tools/mvis skips the build.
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
    *) echo "usage: bench/mpi_bench.sh [--atoms N] [--runs N] [--brick-atoms B] [--only prep|render|import] [--size WxH]" >&2
       exit 1 ;;
  esac
done
case "$ONLY" in both|prep|render|import) ;; *) echo "bench/mpi_bench.sh: --only $ONLY: expected prep, render or import" >&2; exit 1 ;; esac

source bench/common.sh
bench_setup mpi "stamp,case,atoms,size,run,seconds,cpu_seconds,peak_rss_kb,load" append
STAMP="$(date -u +%Y%m%dT%H%M%SZ)-$(git rev-parse --short HEAD 2>/dev/null || echo nogit)"
echo "run stamp $STAMP (rows of bench/results/mpi.csv); load $(cut -d' ' -f1-3 /proc/loadavg)"
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
# row CASE RUN: one CSV row of the last timed_run
row() { echo "$STAMP,$1,$ATOMS,$SIZE,$2,$T,$CPU,$RSS,$(cut -d' ' -f1 /proc/loadavg)" >> "$CSV"; }

# medians LABEL...: the median, min and max of each case of this run and
# the speed-ups over the first (wall and CPU seconds)
medians() {
  /usr/bin/python3 - "$CSV" "$STAMP" "$@" <<'PY'
import csv, statistics, sys
rows = [r for r in csv.DictReader(open(sys.argv[1])) if r["stamp"] == sys.argv[2]]
med, cpu = {}, {}
for case in sys.argv[3:]:
    t = sorted(float(r["seconds"]) for r in rows if r["case"] == case)
    c = sorted(float(r["cpu_seconds"]) for r in rows if r["case"] == case)
    med[case], cpu[case] = statistics.median(t), statistics.median(c)
    print(f"{case}: median {med[case]:.2f} s (min {t[0]:.2f}, max {t[-1]:.2f}) over {len(t)} runs; "
          f"CPU median {cpu[case]:.2f} s (min {c[0]:.2f}, max {c[-1]:.2f})")
a, b, c = sys.argv[3:6]
print(f"speed-up 2 ranks x 1 thread: {med[a] / med[b]:.2f}; 1 rank x 2 threads: {med[a] / med[c]:.2f} "
      f"(CPU seconds over 1 x 1: {cpu[b] / cpu[a]:.2f}, {cpu[c] / cpu[a]:.2f})")
PY
}

if [ "$ONLY" = import ]; then
  $MVIS -q gen random --atoms "$ATOMS" -o "$WORK/big.dump" --force
  echo "import of $WORK/big.dump ($(du -m "$WORK/big.dump" | cut -f1) MB)"
  import_case() {
    local label="$1" r="$2"; shift 2
    mkdir -p "$WORK/$label"
    timed_run "$@" import "$WORK/big.dump" -o "$WORK/$label/s.h5" --brick-atoms "$BRICK" --force ${EXTRA:-}
    row "import-$label" "$r"
    echo "import $label run $r: $T s, CPU $CPU s, peak RSS $((RSS / 1024)) MiB, load $(cut -d' ' -f1 /proc/loadavg)"
  }
  for r in $(seq "$RUNS"); do
    import_case np1-t1 "$r" $MVIS --threads 1
    import_case np2-t1 "$r" mpirun --oversubscribe -np 2 $MVIS --threads 1
    EXTRA=--sort-on-ranks import_case np2-t1-sort "$r" mpirun --oversubscribe -np 2 $MVIS --threads 1
    import_case np1-t2 "$r" $MVIS --threads 2
  done
  medians import-np1-t1 import-np2-t1 import-np1-t2
  medians import-np1-t1 import-np2-t1-sort import-np1-t2  # the 2-rank figure: --sort-on-ranks
  for c in np2-t1 np2-t1-sort np1-t2; do
    cmp -s "$WORK/np1-t1/s.h5" "$WORK/$c/s.h5" && echo "import $c: same store bytes as np1-t1" ||
      { echo "import $c: store differs from np1-t1" >&2; exit 1; }
  done
  exit 0
fi

$MVIS -q gen random --atoms "$ATOMS" -o "$WORK/r.h5" --force
$MVIS -q import "$WORK/r.h5" -o "$WORK/fresh.h5" --brick-atoms "$BRICK" --force

# prep_case LABEL COMMAND...: RUNS preps of a fresh copy of the store
prep_case() {
  local label="$1"; shift
  for r in $(seq "$RUNS"); do
    rm -rf "$WORK/s.h5" "$WORK/s.h5.d" "$WORK/s.h5.prep"
    cp "$WORK/fresh.h5" "$WORK/s.h5"
    timed_run "$@" "$WORK/s.h5" --no-defects --json
    row "$label" "$r"
    echo "$label run $r: $T s, CPU $CPU s, peak RSS $((RSS / 1024)) MiB"
    cp "$WORK/out.txt" "$WORK/$label.json"
  done
}

if [ "$ONLY" != render ]; then
prep_case np1-t1 $MVIS --threads 1 prep
prep_case np2-t1 mpirun --oversubscribe -np 2 $MVIS --threads 1 prep
prep_case np1-t2 $MVIS --threads 2 prep
medians np1-t1 np2-t1 np1-t2

# grow: the points each brick triangulates (its atoms and every atom within
# the mesh's halo of its region) per owned atom, from the brick table
HALO=$(info_field "$WORK/s.h5" mesh halo)
/usr/bin/python3 - "$WORK/np1-t1.json" "$ATOMS" "$WORK/s.h5" "$HALO" <<'PY'
import json, sys
import h5py
import numpy as np
j = json.load(open(sys.argv[1]))["tetra_surface"]
ts = j["task_seconds"]
atoms = int(sys.argv[2])
per_brick = (ts["load"] + ts["delaunay"] + ts["cells_surface"] + ts["write"]) / j["bricks"]
with h5py.File(sys.argv[3], "r") as f:
    pos = f["particles/all/position"][()]
    lo, hi = f["mvis/bricks/lo"][()], f["mvis/bricks/hi"][()]
h = float(sys.argv[4])
points = 0
for b in range(len(lo)):
    d = np.maximum(np.maximum(lo[b] - pos, pos - hi[b]), 0.0)
    points += int(np.count_nonzero((d * d).sum(axis=1) <= h * h))
grow = points / len(pos)
c, m = per_brick * j["bricks"] / atoms, j["seconds"]["merge"] / atoms
print(f"model inputs (1 thread): {j['bricks']} bricks, {per_brick:.3f} s per brick, "
      f"{1e6 * c:.2f} us per atom; sample {j['seconds']['sample']:.2f} s, merge {j['seconds']['merge']:.2f} s; "
      f"grow {grow:.3f} points per owned atom (halo {h:.2f} A)")
print(f"model: bench/mpi_model.py --c {c:.4g} --m {m:.4g} --sample {j['seconds']['sample']:.2f} --grow {grow:.3f}")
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
# (each rank's steps and their CPU seconds in $WORK/trace-LABEL-RUN.rankN,
# for bench/mpi_chain.py)
render_case() {
  local label="$1" r="$2"; shift 2
  rm -f "$WORK/trace-$label-$r".rank*
  MVIS_CHAIN_TRACE="$WORK/trace-$label-$r" timed_run "$@" render "$WORK/s.h5" -o "$WORK/$label.png" --size "$SIZE" --force
  row "render-$label" "$r"
  echo "render $label run $r: $T s (frame $FRAME s), CPU $CPU s, peak RSS $((RSS / 1024)) MiB, load $(cut -d' ' -f1 /proc/loadavg)"
}
# the cases interleaved run by run, so a change of load hits all three;
# MVIS_BASE_BIN=PATH adds a fourth, 2 ranks of that (older) binary
CASES="np2-t1 np1-t2"
for r in $(seq "$RUNS"); do
  render_case np1-t1 "$r" $MVIS --threads 1
  render_case np2-t1 "$r" mpirun --oversubscribe -x MVIS_CHAIN_TRACE -np 2 $MVIS --threads 1
  render_case np1-t2 "$r" $MVIS --threads 2
  if [ -n "${MVIS_BASE_BIN:-}" ]; then
    render_case np2-t1-base "$r" mpirun --oversubscribe -x MVIS_CHAIN_TRACE -np 2 "$MVIS_BASE_BIN" --threads 1
    CASES="np2-t1 np1-t2 np2-t1-base"
  fi
done
medians render-np1-t1 render-np2-t1 render-np1-t2
# the same frames on two free cores: each run's traced steps replayed by the
# chain's rules (this machine is shared: its wall times hold the others' load)
for r in $(seq "$RUNS"); do
  /usr/bin/python3 bench/mpi_chain.py "$WORK/trace-np1-t1-$r" "$WORK/trace-np2-t1-$r"
  /usr/bin/python3 bench/mpi_chain.py --blocking "$WORK/trace-np1-t1-$r" "$WORK/trace-np2-t1-$r"
done
[ -n "${MVIS_BASE_BIN:-}" ] && medians render-np1-t1 render-np2-t1-base render-np1-t2
for c in $CASES; do
  cmp -s "$WORK/np1-t1.png" "$WORK/$c.png" && echo "render $c: same PNG bytes as np1-t1" ||
    { echo "render $c: PNG differs from np1-t1" >&2; exit 1; }
done
