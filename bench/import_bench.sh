#!/usr/bin/env bash
# Import benchmark (issue: foundation). Generates a 16M-atom LAMMPS text
# dump, then measures `mvis import --mem 1G` against `cat FILE > /dev/null`
# on the same (page-cached) file in the same run: median of RUNS runs,
# min-max, atoms/s, MB/s, peak RSS. Then a 64M-atom input once, to show the
# peak RSS does not grow with the input (bounded memory, not luck).
#
# Usage: bench/import_bench.sh [--quick] [--runs N] [--no-64m]
# Appends a table to bench/RESULTS.md and writes bench/results/import.csv.
set -euo pipefail
cd "$(dirname "$0")/.."

ATOMS=16000000
BIG=64000000
RUNS=3
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) ATOMS=2000000; BIG=8000000; shift ;;
    --runs) RUNS="$2"; shift 2 ;;
    --no-64m) BIG=0; shift ;;
    *) echo "usage: bench/import_bench.sh [--quick] [--runs N] [--no-64m]" >&2; exit 1 ;;
  esac
done

cmake --preset release >/dev/null
cmake --build --preset release -j "$(nproc)" --target mvis >/dev/null  # only what is measured
MVIS=build/release/tools/mvis
WORK=bench/work
mkdir -p "$WORK" bench/results
DUMP="$WORK/random_${ATOMS}.dump"
[ -f "$DUMP" ] || $MVIS -q gen random -o "$DUMP" --atoms "$ATOMS" --seed 1
BYTES=$(stat -c %s "$DUMP")
cat "$DUMP" > /dev/null  # warm the page cache for both peers

measure() {  # prints "seconds peak_rss_kb cpu_seconds" (cpu: user + system)
  /usr/bin/time -f "%e %M %U %S" -o "$WORK/time.txt" "$@" > /dev/null
  read -r e m u s < "$WORK/time.txt"
  echo "$e $m $(python3 -c "print(round($u + $s, 2))")"
}

# The machine is shared: the CPU seconds (user + system) of each run are
# recorded beside the wall time, since other jobs stretch the wall time.
CAT_T=() ; IMP_T=() ; IMP_RSS=() ; IMP_CPU=()
for r in $(seq "$RUNS"); do
  read -r t _ _ < <(measure cat "$DUMP")
  CAT_T+=("$t")
  read -r t rss cpu < <(measure $MVIS -q --mem 1G import "$DUMP" -o "$WORK/store.h5" --force)
  IMP_T+=("$t"); IMP_RSS+=("$rss"); IMP_CPU+=("$cpu")
  echo "run $r: cat ${CAT_T[-1]} s, import $t s (cpu $cpu s), peak RSS $((rss / 1024)) MiB, load $(cut -d' ' -f1 /proc/loadavg)"
done
MVIS_TIMING=1 $MVIS -q --mem 1G import "$DUMP" -o "$WORK/store.h5" --force 2> "$WORK/profile.txt" || true

BIG_T="" ; BIG_RSS=""
if [ "$BIG" -gt 0 ]; then
  BDUMP="$WORK/random_${BIG}.dump"
  [ -f "$BDUMP" ] || $MVIS -q gen random -o "$BDUMP" --atoms "$BIG" --seed 1
  read -r BIG_T BIG_RSS BIG_CPU < <(measure $MVIS -q --mem 1G import "$BDUMP" -o "$WORK/store_big.h5" --force)
  echo "$BIG atoms: import $BIG_T s (cpu $BIG_CPU s), peak RSS $((BIG_RSS / 1024)) MiB"
  rm -f "$WORK/store_big.h5"
fi

COMMIT=$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- . ':!bench' || echo "+dirty")
/usr/bin/python3 - "$ATOMS" "$BYTES" "$BIG" "$BIG_T" "$BIG_RSS" "$COMMIT" "$(nproc)" "$WORK/profile.txt" \
  "${CAT_T[*]}" "${IMP_T[*]}" "${IMP_RSS[*]}" "${IMP_CPU[*]}" "${BIG_CPU:-0}" <<'PY'
import datetime, statistics, sys
atoms, size, big, big_t, big_rss, commit, cores, prof = sys.argv[1:9]
cat_t = [float(x) for x in sys.argv[9].split()]
imp_t = [float(x) for x in sys.argv[10].split()]
rss = [int(x) / 1024 for x in sys.argv[11].split()]
cpu = [float(x) for x in sys.argv[12].split()]
big_cpu = float(sys.argv[13])
atoms, size = int(atoms), int(size)
mc, mi = statistics.median(cat_t), statistics.median(imp_t)
rate = atoms / mi
mbs = size / mi / 1e6
peak = max(rss)
def verdict(ok): return "meets target" if ok else "**below target**"
rows = [
  ("import atoms/s", f"{rate/1e6:.2f} M/s (min-max {atoms/max(imp_t)/1e6:.2f}-{atoms/min(imp_t)/1e6:.2f})", ">= 5 M/s", verdict(rate >= 5e6)),
  ("import MB/s of text", f"{mbs:.0f} MB/s", "~200 MB/s", verdict(mbs >= 200)),
  ("import time / cat time", f"{mi/mc:.1f}x (cat {mc:.2f} s, import {mi:.2f} s)", "-", "-"),
  ("import CPU seconds (user + system)", f"{statistics.median(cpu):.2f} s (min-max {min(cpu):.2f}-{max(cpu):.2f})", "-", "-"),
  ("peak RSS, --mem 1G", f"{peak:.0f} MiB", "<= 1229 MiB", verdict(peak <= 1229)),
]
if int(big) > 0:
  br = int(big_rss) / 1024
  rows.append((f"peak RSS, {int(big)/1e6:.0f}M atoms, --mem 1G", f"{br:.0f} MiB ({float(big_t):.1f} s, {int(big)/float(big_t)/1e6:.2f} M atoms/s, cpu {big_cpu:.1f} s)",
               "same as 16M", verdict(br <= 1.1 * peak + 32)))
with open("bench/results/import.csv", "a") as f:
  for name, value, target, v in rows:
    f.write(f"{datetime.date.today()},{commit},{cores},{atoms},\"{name}\",\"{value}\",\"{target}\"\n")
profile = open(prof).read().strip()
with open("bench/RESULTS.md", "a") as f:
  f.write(f"\n### Import, {atoms/1e6:.0f}M-atom LAMMPS dump ({size/1e6:.0f} MB), {datetime.date.today()}, {cores} cores, commit {commit}\n\n")
  f.write(f"Command: `bench/import_bench.sh` (medians of {len(imp_t)} runs; peer `cat FILE > /dev/null` on the same cached file)\n\n")
  f.write("| figure | measured | target | |\n|---|---|---|---|\n")
  for r in rows: f.write("| " + " | ".join(r) + " |\n")
  f.write("\nPhase profile (`MVIS_TIMING=1`, one run):\n\n```\n" + profile + "\n```\n")
for r in rows: print(" | ".join(r))
PY
