#!/usr/bin/env bash
# Store benchmark (issue: store and pipeline architecture). For fcc samples
# of the given sizes: import, then `mvis prep` (tetra+surface, defects),
# then the defects stage alone (other multipliers). Per stage: the seconds
# of its brick phase and of its merge (publishing the stage file), and the
# bytes the process passed to write() (MVIS_TIMING=1 marks, /proc/self/io)
# per atom, beside the size of the stage's own file per atom: a stage that
# writes only its own data writes about its file's size (plus the per-brick
# work files it reads back once). Medians of RUNS runs.
#
# Usage: bench/store_bench.sh [--sizes "1000000 16000000"] [--runs N] [--threads N]
# Appends a table to bench/RESULTS.md and writes bench/results/store.csv.
set -euo pipefail
cd "$(dirname "$0")/.."

SIZES="1000000"
RUNS=3
THREADS=2
while [ $# -gt 0 ]; do
  case "$1" in
    --sizes) SIZES="$2"; shift 2 ;;
    --runs) RUNS="$2"; shift 2 ;;
    --threads) THREADS="$2"; shift 2 ;;
    *) echo "usage: bench/store_bench.sh [--sizes LIST] [--runs N] [--threads N]" >&2; exit 1 ;;
  esac
done

source bench/common.sh
bench_setup store "atoms,run,stage,bricks_s,merge_s,written_b,file_b"

# marks FILE START BRICKS MERGE: "bricks_s merge_s written_bytes" between
# the three timing marks of a stage in an MVIS_TIMING=1 stderr file
marks() {
  /usr/bin/python3 - "$@" <<'PY'
import re, sys
path, start, bricks, merge = sys.argv[1:5]
m = {}
for line in open(path):
    r = re.match(r"timing: (\S+) ([0-9.]+) s, .* written (\d+) B", line)
    if r:
        m[r.group(1)] = (float(r.group(2)), int(r.group(3)))
print(m[bricks][0], m[merge][0], m[merge][1] - m[start][1])
PY
}

for N in $SIZES; do
  $MVIS -q gen fcc --atoms "$N" -o "$WORK/fcc.dump" --force
  for r in $(seq "$RUNS"); do
    rm -rf "$WORK/fcc.h5" "$WORK/fcc.h5.d" "$WORK/fcc.h5.prep"
    MVIS_TIMING=1 $MVIS -q --threads "$THREADS" import "$WORK/fcc.dump" -o "$WORK/fcc.h5" \
      --crystal "$WORK/fcc.dump.crystal.toml" --force 2> "$WORK/import.txt"
    W=$(sed -n 's/.*import.commit .* written \([0-9]*\) B.*/\1/p' "$WORK/import.txt")
    echo "$N,$r,import,,,$W,$(stat -c %s "$WORK/fcc.h5")" >> "$CSV"
    MVIS_TIMING=1 $MVIS -q --threads "$THREADS" prep "$WORK/fcc.h5" 2> "$WORK/prep.txt"
    read -r B M W < <(marks "$WORK/prep.txt" prep.tetra.start prep.tetra.bricks prep.tetra.merge)
    echo "$N,$r,tetra+surface,$B,$M,$W,$(stat -c %s "$WORK/fcc.h5.d/mesh.h5")" >> "$CSV"
    MVIS_TIMING=1 $MVIS -q --threads "$THREADS" prep "$WORK/fcc.h5" --defect-multipliers "1,1,1.$r" \
      2> "$WORK/def.txt"
    read -r B M W < <(marks "$WORK/def.txt" prep.defects.start prep.defects.bricks prep.defects.merge)
    echo "$N,$r,defects,$B,$M,$W,$(stat -c %s "$WORK/fcc.h5.d/defects.h5")" >> "$CSV"
    echo "$N atoms run $r done"
  done
done
rm -rf "$WORK"/fcc.*

COMMIT=$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- . ':!bench' || echo "+dirty")
/usr/bin/python3 - "$CSV" "$COMMIT" "$(nproc)" "$RUNS" "$THREADS" "$SIZES" <<'PY' | tee -a bench/RESULTS.md
import csv, datetime, statistics, sys
path, commit, cores, runs, threads, sizes = sys.argv[1:7]
rows = list(csv.DictReader(open(path)))
print(f"\n### Store stages, {datetime.date.today()}, {cores} cores, {threads} threads, commit {commit}\n")
print(f"Command: `bench/store_bench.sh --sizes \"{sizes}\" --runs {runs}` (medians of {runs} runs, fcc)\n")
print("| atoms | stage | brick phase s | merge s | written B/atom | own file B/atom | written / own file |")
print("|---|---|---|---|---|---|---|")
for n in sizes.split():
    for stage in ("import", "tetra+surface", "defects"):
        rs = [r for r in rows if r["atoms"] == n and r["stage"] == stage]
        if not rs:
            continue
        med = lambda k: statistics.median(float(r[k]) for r in rs)  # noqa: E731
        b = f"{med('bricks_s'):.2f}" if rs[0]["bricks_s"] else "-"
        m = f"{med('merge_s'):.2f}" if rs[0]["merge_s"] else "-"
        w, f = med("written_b") / int(n), med("file_b") / int(n)
        print(f"| {int(n):,} | {stage} | {b} | {m} | {w:.1f} | {f:.1f} | {w / f:.2f} |")
PY
