#!/usr/bin/env bash
# OpenVDB export benchmark (issue 23): `mvis export --to vdb` throughput
# (atoms/s) and file size, medians of RUNS runs, with the extended-XYZ export
# of the same store timed in the same run as the reference (both read every
# atom once; the vdb export also splats each into ~100 voxels per grid).
#  - fcc Cu, N atoms (one species: the `density` grid);
#  - rock salt NaCl, N atoms (density, density_Na, density_Cl);
#  - with --big, fcc at 16 N as well; with --big-only, that one alone.
# Usage: bench/vdb_bench.sh [--atoms N] [--runs R] [--threads T] [--big|--big-only]
# MVIS_BIN=PATH uses that binary (e.g. build/ci/tools/mvis, the same -O2
# flags) instead of building the release preset.
# Appends a table to bench/RESULTS.md.
set -euo pipefail
cd "$(dirname "$0")/.."
ATOMS=1000000
RUNS=3
THREADS=2
BIG=0
while [ $# -gt 0 ]; do
  case "$1" in
    --atoms) ATOMS="$2"; shift 2 ;;
    --runs) RUNS="$2"; shift 2 ;;
    --threads) THREADS="$2"; shift 2 ;;
    --big) BIG=1; shift ;;
    --big-only) BIG=2; shift ;;
    *) echo "usage: bench/vdb_bench.sh [--atoms N] [--runs R] [--threads T] [--big|--big-only]" >&2; exit 1 ;;
  esac
done
if [ -n "${MVIS_BIN:-}" ]; then
  MVIS="$MVIS_BIN"
else
  cmake --preset release >/dev/null
  cmake --build --preset release -j "$(nproc)" --target mvis >/dev/null
  MVIS=build/release/tools/mvis
fi
WORK=bench/work/vdb
CSV=bench/results/vdb.csv
mkdir -p "$WORK" bench/results
echo "sample,atoms,format,run,seconds,user_seconds,peak_rss_kb,bytes" > "$CSV"
LOAD0=$(cut -d' ' -f1 /proc/loadavg)
rm -f "$WORK"/*.vdb "$WORK"/*.extxyz

# one_sample NAME GEN_SAMPLE ATOMS: gen + import, then RUNS rounds of the vdb
# and extxyz exports, interleaved so both see the same load
one_sample() {
  local name="$1" sample="$2" n="$3"
  $MVIS -q gen "$sample" --atoms "$n" -o "$WORK/$name.gen.h5" --force
  $MVIS -q import "$WORK/$name.gen.h5" -o "$WORK/$name.h5" --force
  local t u rss
  for r in $(seq "$RUNS"); do
    for fmt in vdb extxyz; do
      /usr/bin/time -f "%e %U %M" -o "$WORK/time.txt" $MVIS --threads "$THREADS" export "$WORK/$name.h5" \
        --to "$fmt" -o "$WORK/$name.$fmt" --force > "$WORK/out.txt"
      read -r t u rss < "$WORK/time.txt"
      echo "$name,$n,$fmt,$r,$t,$u,$rss,$(stat -c %s "$WORK/$name.$fmt")" >> "$CSV"
      echo "$name $fmt run $r: $t s ($u s user), peak RSS $((rss / 1024)) MiB: $(cat "$WORK/out.txt")"
    done
  done
  rm -f "$WORK/$name.gen.h5" "$WORK/$name.extxyz"
}

if [ "$BIG" != 2 ]; then
  one_sample fcc fcc "$ATOMS"
  one_sample nacl rocksalt "$ATOMS"
fi
if [ "$BIG" != 0 ]; then one_sample fcc16 fcc $((16 * ATOMS)); fi

COMMIT=$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- . ':!bench' || echo "+dirty")
CMD="${MVIS_BIN:+MVIS_BIN=$MVIS_BIN }bench/vdb_bench.sh --atoms $ATOMS --runs $RUNS --threads $THREADS$([ "$BIG" = 1 ] && echo " --big" || true)$([ "$BIG" = 2 ] && echo " --big-only" || true)"
/usr/bin/python3 - "$CSV" "$COMMIT" "$CMD" "$THREADS" "$LOAD0 at the start, $(cut -d' ' -f1 /proc/loadavg) at the end" <<'PY'
import csv, datetime, statistics, sys
path, commit, cmd, threads, load = sys.argv[1:]
rows = list(csv.DictReader(open(path)))
out = [f"\n### OpenVDB export, {datetime.date.today()}, 2 cores, {threads} threads, commit {commit}\n\n",
       f"Command: `{cmd}` (medians of the runs, vdb and extxyz interleaved in the same run; load {load})\n\n",
       "| sample | atoms | vdb export (wall) | atoms/s (wall) | CPU (user) | .vdb size | bytes/atom | extxyz export (same run, wall / user) | vdb / extxyz (wall) |\n",
       "|---|---|---|---|---|---|---|---|---|\n"]
for name in dict.fromkeys(r["sample"] for r in rows):
    v = [r for r in rows if r["sample"] == name and r["format"] == "vdb"]
    x = [r for r in rows if r["sample"] == name and r["format"] == "extxyz"]
    n = int(v[0]["atoms"])
    tv = statistics.median(float(r["seconds"]) for r in v)
    tx = statistics.median(float(r["seconds"]) for r in x)
    uv = statistics.median(float(r["user_seconds"]) for r in v)
    ux = statistics.median(float(r["user_seconds"]) for r in x)
    size = int(v[-1]["bytes"])
    rss = max(int(r["peak_rss_kb"]) for r in v)
    out.append(f"| {name} | {n:,} | {tv:.2f} s ({min(float(r['seconds']) for r in v):.2f}–"
               f"{max(float(r['seconds']) for r in v):.2f}), peak RSS {rss // 1024} MiB | {n / tv:,.0f} | {uv:.2f} s | "
               f"{size / 2**20:.1f} MiB | {size / n:.1f} | {tx:.2f} s / {ux:.2f} s | {tv / tx:.2f}× |\n")
open("bench/RESULTS.md", "a").write("".join(out))
print("".join(out))
PY
