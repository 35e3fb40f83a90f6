#!/usr/bin/env bash
# Defects benchmark (issue: defect quantification). The defects stage of
# `mvis prep` on an fcc crystal (1M atoms, default LNR) and on the 1M-atom
# dislocation sample, against LAMMPS `compute cna/atom` run through `rerun`
# on the same atoms in the same run (what a scientist would use instead).
# The mvis figure is the whole `mvis prep` command with the tetra and
# surface stages already done (their no-op check is included): each run
# changes the vacancy multiplier so the defects stage recomputes. LAMMPS's
# figure is its whole run (it reads the dump and classifies every atom).
# Medians of RUNS runs, min-max, peak RSS.
#
# Usage: bench/defects_bench.sh [--quick] [--runs N] [--threads N] [--mvis BIN]
# (--mvis: time BIN, e.g. a saved copy of an older build, instead of the
# build; the table names it)
# Appends a table to bench/RESULTS.md and writes bench/results/defects.csv.
set -euo pipefail
cd "$(dirname "$0")/.."

ARGS="$*"
ATOMS=1000000
RUNS=3
THREADS=2
BIN=
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) ATOMS=200000; RUNS=1; shift ;;
    --runs) RUNS="$2"; shift 2 ;;
    --threads) THREADS="$2"; shift 2 ;;
    --mvis) BIN="$2"; shift 2 ;;
    *) echo "usage: bench/defects_bench.sh [--quick] [--runs N] [--threads N] [--mvis BIN]" >&2; exit 1 ;;
  esac
done

source bench/common.sh
bench_setup defects "case,atoms,run,seconds,peak_rss_kb"
[ -n "$BIN" ] && MVIS="$BIN"

for S in fcc cu-line-defect; do
  $MVIS -q gen "$S" --atoms "$ATOMS" -o "$WORK/$S.dump" --force
  $MVIS -q import "$WORK/$S.dump" -o "$WORK/$S.h5" --crystal "$WORK/$S.dump.crystal.toml" --force
  $MVIS -q --threads "$THREADS" prep "$WORK/$S.h5"  # tetra, surface, defects once
  N=$(info_field "$WORK/$S.h5" atoms)
  for r in $(seq "$RUNS"); do
    sync
    /usr/bin/time -f "%e %M" -o "$WORK/time.txt" $MVIS -q --threads "$THREADS" prep "$WORK/$S.h5" \
      --defect-multipliers "1,1,1.$r" > /dev/null
    read -r t rss < "$WORK/time.txt"
    echo "$S: mvis prep (defects stage),$N,$r,$t,$rss" >> "$CSV"
    echo "$S defects run $r: $t s, peak RSS $((rss / 1024)) MiB"
  done
  lammps_cna_input "$WORK/$S.dump" "$WORK/cna.out" "$WORK/in.cna"
  measure "$S: LAMMPS rerun + compute cna/atom" "$N" lmp -log none -screen none -in "$WORK/in.cna"
done
rm -f "$WORK"/*.dump "$WORK"/*.h5 "$WORK"/cna.out
rm -rf "$WORK"/*.prep

COMMIT=$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- . ':!bench' || echo "+dirty")
[ -n "$BIN" ] && COMMIT="binary $BIN (checkout $COMMIT)"
/usr/bin/python3 - "$CSV" "$COMMIT" "$(nproc)" "$RUNS" "$THREADS" "$ARGS" <<'PY' | tee -a bench/RESULTS.md
import csv, datetime, statistics, sys
path, commit, cores, runs, threads, args = sys.argv[1:7]
rows = {}
for r in csv.DictReader(open(path)):
    rows.setdefault(r["case"], []).append(r)
med = lambda c: statistics.median(float(r["seconds"]) for r in rows[c])
print(f"\n### Defects, {datetime.date.today()}, {cores} cores, {threads} threads, commit {commit}\n")
print(f"Command: `bench/defects_bench.sh{' ' + args if args else ''}` (medians of {runs} runs)\n")
print("| case | atoms | median s | min-max s | M atoms/s | peak RSS MiB |")
print("|---|---|---|---|---|---|")
for c, v in rows.items():
    n = int(v[0]["atoms"])
    t = [float(r["seconds"]) for r in v]
    print(f"| {c} | {n:,} | {med(c):.2f} | {min(t):.2f}-{max(t):.2f} | {n / med(c) / 1e6:.2f} | "
          f"{max(int(r['peak_rss_kb']) for r in v) / 1024:.0f} |")
print()
for s in ("fcc", "cu-line-defect"):
    m, l = f"{s}: mvis prep (defects stage)", f"{s}: LAMMPS rerun + compute cna/atom"
    if m in rows and l in rows:
        n = int(rows[m][0]["atoms"])
        rate = n / med(m) / 1e6
        ratio = med(l) / med(m)
        print(f"- {s}: {rate:.2f} M atoms/s (target >= 1: {'meets' if rate >= 1 else '**below target**'}), "
              f"{ratio:.1f}x LAMMPS cna/atom (target >= 3: {'meets' if ratio >= 3 else '**below target**'})")
PY
