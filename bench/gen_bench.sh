#!/usr/bin/env bash
# Generator benchmark (issue: sample generators). Throughput of `mvis gen`
# at 16M atoms to LAMMPS dump and to H5MD, for a plain lattice (fcc) and a
# defect sample with a displacement field and ground truth
# (cu-line-defect), plus the paper-size sponge. Peers in the same run:
# LAMMPS making the same fcc block and writing it with write_dump (what a
# scientist would otherwise use), and `cat` writing the same bytes (the
# disk's own speed). Medians of RUNS runs, min-max, peak RSS.
#
# Usage: bench/gen_bench.sh [--quick] [--runs N]
# Appends a table to bench/RESULTS.md and writes bench/results/gen.csv.
set -euo pipefail
cd "$(dirname "$0")/.."

ATOMS=16000000
RUNS=3
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) ATOMS=2000000; RUNS=1; shift ;;
    --runs) RUNS="$2"; shift 2 ;;
    *) echo "usage: bench/gen_bench.sh [--quick] [--runs N]" >&2; exit 1 ;;
  esac
done

source bench/common.sh
bench_setup gen "case,atoms,run,seconds,peak_rss_kb"

count_of() { info_field "$1" atoms; }

for S in fcc cu-line-defect; do
  measure "$S to h5md" "$ATOMS" $MVIS -q gen "$S" --atoms "$ATOMS" -o "$WORK/$S.h5" --force
  measure "$S to lammps-dump" "$ATOMS" $MVIS -q gen "$S" --atoms "$ATOMS" -o "$WORK/$S.dump" --force
done
$MVIS -q gen sponge -o "$WORK/sponge.h5" --force
measure "sponge at the paper size to h5md" "$(count_of "$WORK/sponge.h5")" $MVIS -q gen sponge -o "$WORK/sponge.h5" --force
# the same bytes written by cat: the disk's speed
measure "cat of the fcc dump" "$ATOMS" sh -c "cat $WORK/fcc.dump > $WORK/copy.dump"
measure "cat of the fcc h5md" "$ATOMS" sh -c "cat $WORK/fcc.h5 > $WORK/copy.h5"
rm -f "$WORK/copy.dump" "$WORK/copy.h5"
# LAMMPS builds an fcc block of the same size and writes a text dump
N=$(/usr/bin/python3 -c "import math; print(math.ceil(($ATOMS / 4) ** (1 / 3)))")
LATOMS=$((4 * N * N * N))
cat > "$WORK/in.gen" <<LMP
units metal
boundary p p p
lattice fcc 3.615
region box block 0 $N 0 $N 0 $N
create_box 1 box
create_atoms 1 box
mass 1 63.546
write_dump all custom $WORK/lammps.dump id type x y z modify format float %.6f
LMP
measure "LAMMPS create_atoms + write_dump (fcc)" "$LATOMS" lmp -log none -screen none -in "$WORK/in.gen"
FCC_N=$(head -4 "$WORK/fcc.dump" | tail -1)
rm -f "$WORK"/*.dump "$WORK"/*.h5

COMMIT=$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- . ':!bench' || echo "+dirty")
/usr/bin/python3 - "$CSV" "$COMMIT" "$(nproc)" "$RUNS" <<'PY' | tee -a bench/RESULTS.md
import csv, datetime, statistics, sys
path, commit, cores, runs = sys.argv[1:5]
rows = {}
for r in csv.DictReader(open(path)):
    rows.setdefault(r["case"], []).append((int(r["atoms"]), float(r["seconds"]), int(r["peak_rss_kb"])))
def rate(case):
    v = rows[case]
    t = [x[1] for x in v]
    return v[0][0] / statistics.median(t), v[0][0] / max(t), v[0][0] / min(t), statistics.median(t), max(x[2] for x in v) / 1024
print(f"\n### Generators, {datetime.date.today()}, {cores} cores, commit {commit}\n")
print(f"Command: `bench/gen_bench.sh` (medians of {runs} runs, min-max in brackets)\n")
print("| case | atoms | median time | atoms/s | peak RSS |")
print("|---|---|---|---|---|")
for case, v in rows.items():
    r, lo, hi, t, rss = rate(case)
    print(f"| {case} | {v[0][0]:,} | {t:.2f} s | {r/1e6:.2f} M/s ({lo/1e6:.2f}-{hi/1e6:.2f}) | {rss:.0f} MiB |")
h5 = rate("fcc to h5md")[0]
cu = rate("cu-line-defect to h5md")[0]
dump = rate("fcc to lammps-dump")[0]
lmp = rate("LAMMPS create_atoms + write_dump (fcc)")[0]
catd = rate("cat of the fcc dump")[3]
print()
print(f"- fcc to H5MD: {h5/1e6:.2f} M atoms/s, target >= 5 M/s: {'meets target' if h5 >= 5e6 else '**below target**'}")
print(f"- cu-line-defect (field + ground truth) to H5MD: {cu/1e6:.2f} M atoms/s: {'meets target' if cu >= 5e6 else '**below target**'}")
print(f"- fcc text dump: {dump/1e6:.2f} M atoms/s = {dump/lmp:.1f}x LAMMPS write_dump ({lmp/1e6:.2f} M/s); "
      f"{rate('fcc to lammps-dump')[3]/catd:.1f}x the time cat takes to write the same bytes")
PY
