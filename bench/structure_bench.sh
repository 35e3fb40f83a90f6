#!/usr/bin/env bash
# Structure benchmark (issue 25): the `structure` stage of `mvis prep`
# (cna + csp, one neighbour pass) against LAMMPS `rerun` with
# `compute cna/atom` + `compute centro/atom 12` on the same atoms in the
# same run: a periodic fcc crystal of ATOMS atoms made by LAMMPS itself
# (lattice fcc 3.615, N^3 cells). The mvis figure is the stage's own wall
# time (prep --json structure.seconds.total) and the whole `mvis prep
# --tetra none` command (no mesh stages) with its peak RSS; LAMMPS's is its
# whole rerun (reads the dump, classifies, writes the dump).
#
# Usage: bench/structure_bench.sh [--cells N] [--threads N] [--runs N] [--mvis BIN]
# Runs mvis and LAMMPS in turn --runs times (default 3; each mvis run on a
# fresh import, so the stage runs) and prints the medians, wall and CPU
# (user + sys) seconds, and the load; appends the table to bench/RESULTS.md.
set -euo pipefail
cd "$(dirname "$0")/.."
CELLS=63   # 63^3 x 4 = 1,000,188 atoms
THREADS=2
RUNS=3
MVIS=build/ci/tools/mvis
while [ $# -gt 0 ]; do
  case "$1" in
    --cells) CELLS="$2"; shift 2 ;;
    --threads) THREADS="$2"; shift 2 ;;
    --runs) RUNS="$2"; shift 2 ;;
    --mvis) MVIS="$2"; shift 2 ;;
    *) echo "usage: bench/structure_bench.sh [--cells N] [--threads N] [--runs N] [--mvis BIN]" >&2; exit 1 ;;
  esac
done
WORK=$PWD/bench/work/structure
mkdir -p "$WORK"
CUT=3.087
cat > "$WORK/make.lmp" <<LMP
units metal
atom_style atomic
boundary p p p
lattice fcc 3.615
region box block 0 $CELLS 0 $CELLS 0 $CELLS
create_box 1 box
create_atoms 1 box
mass 1 63.546
displace_atoms all random 0.05 0.05 0.05 25
write_dump all custom $WORK/fcc.dump id element x y z modify element Cu format float %.17g
LMP
(cd "$WORK" && lmp -in make.lmp -log none -screen none)
ATOMS=$(sed -n 4p "$WORK/fcc.dump")
cat > "$WORK/rerun.lmp" <<LMP
units metal
atom_style atomic
boundary p p p
lattice fcc 3.615
region box block 0 $CELLS 0 $CELLS 0 $CELLS
create_box 1 box
mass 1 63.546
pair_style zero 5.8
pair_coeff * *
compute c all cna/atom $CUT
compute s all centro/atom 12
dump d all custom 1 $WORK/lmp.out id c_c c_s
rerun $WORK/fcc.dump dump x y z box yes
LMP
# the same atoms give the same store id, whose stage files a re-import
# keeps: each run starts without them, or it would time a finished stage
: > "$WORK/runs.txt"
for run in $(seq "$RUNS"); do
  rm -rf "$WORK/fcc.h5" "$WORK/fcc.h5.d"
  $MVIS -q import "$WORK/fcc.dump" -o "$WORK/fcc.h5" --force
  L0=$(cut -d' ' -f1 /proc/loadavg)
  /usr/bin/time -f "%e %U %S %M" -o "$WORK/mvis.time" $MVIS -q --threads "$THREADS" prep "$WORK/fcc.h5" --tetra none \
    --no-defects --structure "cna:$CUT,csp:12" --json > "$WORK/mvis.json"
  STAGE=$(/usr/bin/python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['structure']['seconds']['total'])" "$WORK/mvis.json")
  /usr/bin/time -f "%e %U %S %M" -o "$WORK/lmp.time" lmp -in "$WORK/rerun.lmp" -log none -screen none
  L1=$(cut -d' ' -f1 /proc/loadavg)
  echo "$STAGE $(cat "$WORK/mvis.time") $(cat "$WORK/lmp.time") $L0 $L1" >> "$WORK/runs.txt"
done
REV=$(git rev-parse --short HEAD)
TABLE=$(/usr/bin/python3 - "$ATOMS" "$THREADS" "$REV" "$CELLS" "$RUNS" "$WORK/runs.txt" <<'PY'
import statistics as st, sys
atoms, threads, rev, cells, runs, path = sys.argv[1:]
atoms = int(atoms)
rows = [list(map(float, l.split())) for l in open(path) if l.strip()]
# stage, mvis wall user sys rss, lmp wall user sys rss, load before, after
med = lambda k: st.median(r[k] for r in rows)
stage, mt, mcpu, mrss = med(0), med(1), st.median(r[2] + r[3] for r in rows), max(r[4] for r in rows)
lt, lcpu, lrss = med(5), st.median(r[6] + r[7] for r in rows), max(r[8] for r in rows)
loads = [x for r in rows for x in r[9:11]]
print(f"### Structure stage (cna + csp) vs LAMMPS rerun, {atoms:,} fcc atoms, {threads} threads, commit {rev}\n")
print(f"Command: `bench/structure_bench.sh --cells {cells} --threads {threads} --runs {runs}` (periodic fcc made by LAMMPS, noise 0.05 A;")
print("mvis `prep --tetra none --structure cna:3.087,csp:12` on a fresh import each run; LAMMPS `rerun` with cna/atom 3.087 +")
print(f"centro/atom 12; the two in turn, medians of {len(rows)}; load {min(loads):.1f}-{max(loads):.1f})\n")
print("| | wall s | atoms/s (wall) | CPU s (user + sys) | peak RSS |\n|---|---|---|---|---|")
print(f"| mvis structure stage | {stage:.3f} | {atoms / stage / 1e6:.2f} M/s | - | - |")
print(f"| mvis prep command (--tetra none: structure only) | {mt:.2f} | {atoms / mt / 1e6:.2f} M/s | {mcpu:.2f} | {int(mrss) // 1024} MiB |")
print(f"| LAMMPS rerun (1 MPI rank) | {lt:.2f} | {atoms / lt / 1e6:.2f} M/s | {lcpu:.2f} | {int(lrss) // 1024} MiB |")
print(f"\nmvis stage / LAMMPS wall: {lt / stage:.2f}x faster (target >= 3x, >= 2 M atoms/s); per run: "
      + ", ".join(f"{r[5] / r[0]:.2f}x" for r in rows) + "\n")
PY
)
echo "$TABLE"
printf '\n%s\n' "$TABLE" >> bench/RESULTS.md
