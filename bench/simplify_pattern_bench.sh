#!/usr/bin/env bash
# Simplify on a pattern mesh (issue 20 item 5) against the Delaunay mesh of
# the same atoms, same run: a perfect fcc block with free faces, `mvis prep
# --tetra delaunay|pattern`, then the simplify stage alone (its JSON
# seconds and the command's user CPU seconds), for each channel and, on the
# pattern mesh, each --simplify-block size (0: every pattern tet expanded
# and collapsed). Medians of --runs, the runs interleaved.
#
# Usage: bench/simplify_pattern_bench.sh [--atoms N] [--brick-atoms N] [--threads N] [--runs N]
#                                        [--blocks "4 0"] [--channels "defects species"] [--mvis BIN]
# Prints a table and appends it to bench/RESULTS.md.
set -euo pipefail
cd "$(dirname "$0")/.."
ATOMS=250000
BRICK=0
THREADS=2
RUNS=3
BLOCKS="4 0"
CHANNELS="defects species"
MVIS=build/release/tools/mvis
while [ $# -gt 0 ]; do
  case "$1" in
    --atoms) ATOMS="$2"; shift 2 ;;
    --brick-atoms) BRICK="$2"; shift 2 ;;
    --threads) THREADS="$2"; shift 2 ;;
    --runs) RUNS="$2"; shift 2 ;;
    --blocks) BLOCKS="$2"; shift 2 ;;
    --channels) CHANNELS="$2"; shift 2 ;;
    --mvis) MVIS="$2"; shift 2 ;;
    *) echo "usage: bench/simplify_pattern_bench.sh [--atoms N] [--brick-atoms N] [--threads N] [--runs N] [--blocks LIST] [--channels LIST] [--mvis BIN]" >&2; exit 1 ;;
  esac
done
WORK=$PWD/bench/work/simplify-pattern
mkdir -p "$WORK"
ROWS="$WORK/rows.txt"
: > "$ROWS"
base="$WORK/fcc-$ATOMS"
if [ ! -f "$base.dump" ]; then
  $MVIS -q gen fcc --atoms "$ATOMS" -o "$base.dump" --force
  sed -i '/ITEM: BOX BOUNDS/s/pp/ff/g' "$base.dump"  # free faces: --tetra pattern takes free cells only
fi
brick=()
[ "$BRICK" -gt 0 ] && brick=(--brick-atoms "$BRICK")
for t in delaunay pattern; do
  rm -rf "$WORK/$t.h5" "$WORK/$t.h5.d" "$WORK/$t.h5.prep"
  $MVIS -q import "$base.dump" -o "$WORK/$t.h5" --crystal "$base.dump.crystal.toml" "${brick[@]}" --force
  $MVIS -q --threads "$THREADS" prep "$WORK/$t.h5" --tetra "$t"
done
# one simplify-stage run: mesh, channel, block -> a row
one() {
  local t="$1" ch="$2" k="$3" extra=()
  [ "$t" = pattern ] && extra=(--simplify-block "$k")
  rm -f "$WORK/$t.h5.d/simplified.h5"
  /usr/bin/time -f "%U %S %e %M" -o "$WORK/time.txt" \
    $MVIS -q --threads "$THREADS" prep "$WORK/$t.h5" --tetra "$t" --simplify --simplify-for "$ch" "${extra[@]}" --json \
    > "$WORK/s.json"
  /usr/bin/python3 - "$WORK/s.json" "$WORK/time.txt" "$t" "$ch" "$k" "$(cut -d' ' -f1 /proc/loadavg)" >> "$ROWS" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))["simplify"]
u, sy, e, m = open(sys.argv[2]).read().split()[-4:]
print(sys.argv[3], sys.argv[4], sys.argv[5], s["full_tets"], s["tets"], s["blocks"], s["blocks_tried"],
      s["seconds"]["total"], u, e, m, sys.argv[6])
PY
}
for r in $(seq "$RUNS"); do
  for ch in $CHANNELS; do
    one delaunay "$ch" -
    for k in $BLOCKS; do one pattern "$ch" "$k"; done
  done
done
REV=$(git rev-parse --short HEAD)
TABLE=$(/usr/bin/python3 - "$ROWS" "$REV" "$ATOMS" "$BRICK" "$THREADS" "$RUNS" "$BLOCKS" "$CHANNELS" <<'PY'
import sys, statistics, collections
rows, rev, atoms, brick, threads, runs, blocks, channels = sys.argv[1:]
g = collections.OrderedDict()
for l in open(rows):
    t, ch, k, full, tets, nb, tried, secs, user, wall, rss, load = l.split()
    g.setdefault((ch, t, k), []).append((int(full), int(tets), int(nb), int(tried), float(secs), float(user), int(rss), float(load)))
print(f"### Simplify on a pattern mesh vs the Delaunay mesh (issue 20), commit {rev}, {threads} threads\n")
print(f"Command: `bench/simplify_pattern_bench.sh --atoms {atoms} --brick-atoms {brick} --threads {threads} --runs {runs} "
      f"--blocks \"{blocks}\" --channels \"{channels}\"` (brick-atoms 0: import's default)\n")
print("| lossless for | mesh | --simplify-block | full tets | simplified tets | ratio | blocks made / whole in a brick | stage s (median; runs) | user CPU s (median) | peak RSS MiB | load |")
print("|---|---|---|---|---|---|---|---|---|---|---|")
for (ch, t, k), v in g.items():
    full, tets, nb, tried = v[0][:4]
    secs = [x[4] for x in v]; user = [x[5] for x in v]
    print(f"| {ch} | {t} | {k} | {full:,} | {tets:,} | {100 * tets / full:.2f} % | {nb} / {tried} | "
          f"{statistics.median(secs):.2f} ({', '.join(f'{x:.2f}' for x in secs)}) | {statistics.median(user):.2f} | "
          f"{max(x[6] for x in v) // 1024} | {min(x[7] for x in v):.1f}–{max(x[7] for x in v):.1f} |")
PY
)
echo "$TABLE"
printf '\n%s\n' "$TABLE" >> bench/RESULTS.md
