#!/usr/bin/env bash
# Cost of checking each deflated chunk's inflated size before HDF5 reads it
# (issue 24; h5::check_readable: the raw chunk read again, its Fletcher32
# sum and a libdeflate inflate into a bounded buffer). Two binaries, the
# same -O2 build without and with the check, run interleaved (base, new,
# base, ...) so both see the same machine load, on one store of ATOMS random
# atoms written by NEW:
#   - verify (every chunk of the store read), 1 thread;
#   - import of the store as H5MD (positions, ids and species read), 1 thread.
# CPU seconds (user + sys) per run, medians of RUNS runs and their ratio.
# Usage: bench/inflate_check_bench.sh BASE_MVIS NEW_MVIS [RUNS] [ATOMS]
# Prints a Markdown table (paste it into bench/RESULTS.md with the commits)
# and writes bench/results/inflate_check.csv.
set -euo pipefail
cd "$(dirname "$0")/.."
BASE=$1 NEW=$2 RUNS=${3:-5} ATOMS=${4:-2000000}
WORK=bench/work/inflate_check
CSV=bench/results/inflate_check.csv
mkdir -p "$WORK" bench/results
echo "step,variant,run,cpu_s,wall_s" > "$CSV"
"$NEW" -q gen random --atoms "$ATOMS" --seed 7 -o "$WORK/r.dump" --force
"$NEW" -q import "$WORK/r.dump" -o "$WORK/s.h5" --force
rm -f "$WORK/r.dump"
run() {
  local step=$1 variant=$2 r=$3 exe=$BASE
  [ "$variant" = new ] && exe=$NEW
  shift 3
  sync
  /usr/bin/time -f "%U %S %e" -o "$WORK/time.txt" "$exe" -q --threads 1 "$@" > /dev/null
  read -r u s e < <(tail -1 "$WORK/time.txt")
  echo "$step,$variant,$r,$(awk -v u="$u" -v s="$s" 'BEGIN {printf "%.2f", u + s}'),$e" >> "$CSV"
}
for r in $(seq "$RUNS"); do
  for v in base new; do run verify "$v" "$r" verify "$WORK/s.h5"; done
  # the same output name (it is inside the store), each kept for the cmp
  for v in base new; do
    run import "$v" "$r" import "$WORK/s.h5" --format h5md -o "$WORK/o.h5" --force
    mv "$WORK/o.h5" "$WORK/o_$v.h5"
  done
done
cmp "$WORK/o_base.h5" "$WORK/o_new.h5" && echo "imported stores byte-identical"
rm -f "$WORK"/*.h5
/usr/bin/python3 - "$CSV" <<'PY'
import csv, statistics, sys
rows = list(csv.DictReader(open(sys.argv[1])))
print("| command | base (CPU s per run) | new | new / base |\n|---|---|---|---|")
for step in ("verify", "import"):
    v = {k: [float(r["cpu_s"]) for r in rows if r["step"] == step and r["variant"] == k] for k in ("base", "new")}
    mb, mn = statistics.median(v["base"]), statistics.median(v["new"])
    f = lambda xs: ", ".join(f"{x:.2f}" for x in xs)
    print(f"| {step} | {f(v['base'])} (median {mb:.2f}) | {f(v['new'])} ({mn:.2f}) | {mn / mb:.3f} |")
PY
