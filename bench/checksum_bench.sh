#!/usr/bin/env bash
# Checksum cost (issue 24: target <= 5 % on import and render). The same
# binary with and without the Fletcher32 checksums (MVIS_NO_CHECKSUM=1, a
# knob for this measurement only), runs interleaved (with, without, with,
# ...) so both see the same machine load:
#   - import of a 2M-atom random LAMMPS dump (88.8 MB), 1 thread;
#   - render of a 200k-atom fcc store (tetra + surface), 1 thread; each
#     variant renders a store written the same way (with or without).
# The figure is CPU seconds (user + sys) per run, which waiting for a
# loaded machine's CPU or disk does not inflate as it does wall time;
# medians of RUNS runs (default 5) and the ratio of the medians.
#
# Usage: bench/checksum_bench.sh [--runs N] [--atoms N] [--render-atoms N] [--steps import,render]
# Appends a table to bench/RESULTS.md and writes bench/results/checksum.csv.
set -euo pipefail
cd "$(dirname "$0")/.."

ARGS="$*"
RUNS=5
ATOMS=2000000
RATOMS=200000
STEPS=import,render
while [ $# -gt 0 ]; do
  case "$1" in
    --runs) RUNS="$2"; shift 2 ;;
    --atoms) ATOMS="$2"; shift 2 ;;
    --render-atoms) RATOMS="$2"; shift 2 ;;
    --steps) STEPS="$2"; shift 2 ;;
    *) echo "usage: bench/checksum_bench.sh [--runs N] [--atoms N] [--render-atoms N] [--steps import,render]" >&2; exit 1 ;;
  esac
done

source bench/common.sh
bench_setup checksum "step,variant,run,cpu_s,wall_s"

# cpu_run STEP VARIANT RUN COMMAND...: one run under /usr/bin/time, a CSV row.
cpu_run() {
  local step="$1" variant="$2" r="$3"; shift 3
  local env=()
  [ "$variant" = without ] && env=(MVIS_NO_CHECKSUM=1)
  sync
  env "${env[@]}" /usr/bin/time -f "%U %S %e" -o "$WORK/time.txt" "$@" > /dev/null
  read -r u s e < <(tail -1 "$WORK/time.txt")
  local cpu
  cpu=$(awk -v u="$u" -v s="$s" 'BEGIN {printf "%.2f", u + s}')
  echo "$step,$variant,$r,$cpu,$e" >> "$CSV"
  echo "$step $variant run $r: $cpu CPU s ($e s wall)"
}

has() { [[ ",$STEPS," == *",$1,"* ]]; }
$MVIS -q gen random --atoms "$ATOMS" --seed 7 -o "$WORK/r.dump" --force
$MVIS -q gen fcc --atoms "$RATOMS" -o "$WORK/f.dump" --force
has render && for v in with without; do
  env=()
  [ "$v" = without ] && env=(MVIS_NO_CHECKSUM=1)
  env "${env[@]}" $MVIS -q import "$WORK/f.dump" -o "$WORK/f_$v.h5" --brick-atoms 50000 --force
  env "${env[@]}" $MVIS -q prep "$WORK/f_$v.h5" --alpha 3 --no-defects
done
# the knob must change what is written, else the comparison means nothing
MVIS_NO_CHECKSUM=1 $MVIS -q import "$WORK/f.dump" -o "$WORK/knob.h5" --force
$MVIS verify "$WORK/knob.h5" | grep -q "without checksums" || { echo "$0: MVIS_NO_CHECKSUM had no effect" >&2; exit 1; }

for r in $(seq "$RUNS"); do
  has import && for v in with without; do
    cpu_run import "$v" "$r" $MVIS -q --threads 1 import "$WORK/r.dump" -o "$WORK/r_$v.h5" --force
  done
  has render && for v in with without; do
    cpu_run render "$v" "$r" $MVIS -q --threads 1 render "$WORK/f_$v.h5" -o "$WORK/f_$v.png" --size 480x360 --force
  done
done
rm -rf "$WORK"/*.dump "$WORK"/*.h5 "$WORK"/*.h5.d "$WORK"/*.png

COMMIT=$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- . ':!bench' || echo "+dirty")
/usr/bin/python3 - "$CSV" "$COMMIT" "$(nproc)" "$RUNS" "$ARGS" "$(uptime | sed 's/.*load average: //')" <<'PY' | tee -a bench/RESULTS.md
import csv, datetime, statistics, sys
path, commit, cores, runs, args, load = sys.argv[1:]
rows = list(csv.DictReader(open(path)))
print(f"\n### Checksum cost, {datetime.date.today()} ({cores} cores, commit {commit}, load at the end {load})\n")
print(f"`bench/checksum_bench.sh {args}`".replace(" `", "`") + f": {runs} interleaved runs per variant, 1 thread, "
      "CPU seconds (user + sys); without = `MVIS_NO_CHECKSUM=1`.\n")
print("| step | with checksums, CPU s | without, CPU s | median with / without | wall s median with / without |")
print("|---|---|---|---|---|")
for step in ("import", "render"):
    if not any(r["step"] == step for r in rows):
        continue
    cpu = {v: [float(r["cpu_s"]) for r in rows if r["step"] == step and r["variant"] == v] for v in ("with", "without")}
    wall = {v: [float(r["wall_s"]) for r in rows if r["step"] == step and r["variant"] == v] for v in ("with", "without")}
    m = {v: statistics.median(cpu[v]) for v in cpu}
    print(f"| {step} | {', '.join(f'{x:.2f}' for x in cpu['with'])} | {', '.join(f'{x:.2f}' for x in cpu['without'])} "
          f"| {m['with'] / m['without']:.3f} | {statistics.median(wall['with']):.2f} / {statistics.median(wall['without']):.2f} |")
PY
