#!/usr/bin/env bash
# Periodic-cell benchmark (issue 17). Two figures, each in one run:
#  1. `mvis prep --alpha none` (tetra+surface) of N random points in a
#     periodic cube against CGAL's Periodic_3_Delaunay_triangulation_3
#     (sequential, bench/cgal_delaunay_peer periodic) on the same store;
#  2. the overhead of periodicity on an fcc crystal: prep (tetra+surface,
#     then defects) of the periodic crystal against the same atoms with the
#     cell's faces free.
# Usage: bench/periodic_bench.sh [--atoms N] [--threads T]
# Appends a table to bench/RESULTS.md.
set -euo pipefail
cd "$(dirname "$0")/.."
ATOMS=1000000
THREADS=2
while [ $# -gt 0 ]; do
  case "$1" in
    --atoms) ATOMS="$2"; shift 2 ;;
    --threads) THREADS="$2"; shift 2 ;;
    *) echo "usage: bench/periodic_bench.sh [--atoms N] [--threads T]" >&2; exit 1 ;;
  esac
done
cmake --preset release >/dev/null
cmake --build --preset release -j "$(nproc)" --target mvis cgal_delaunay_peer >/dev/null
MVIS=build/release/tools/mvis
PEER=build/release/bench/cgal_delaunay_peer
W=bench/work/periodic
rm -rf "$W" && mkdir -p "$W"
secs() { /usr/bin/time -f "%e" -o "$W/t" "$@" > "$W/out" 2> "$W/err" || { cat "$W/err" >&2; exit 1; }; cat "$W/t"; }

$MVIS -q gen random --periodic --atoms "$ATOMS" -o "$W/r.dump" --seed 1
$MVIS -q import "$W/r.dump" -o "$W/r.h5"
R_PREP=$(secs $MVIS -q --threads "$THREADS" prep "$W/r.h5" --alpha none --no-defects)
R_TETS=$($MVIS info "$W/r.h5" --json | python3 -c 'import json,sys; print(json.load(sys.stdin)["mesh"]["tets"])')
$PEER "$W/r.h5" periodic > "$W/peer.json"
P_BUILD=$(python3 -c 'import json; print(json.load(open("'"$W"'/peer.json"))["build_s"])')
P_CELLS=$(python3 -c 'import json; print(json.load(open("'"$W"'/peer.json"))["cells"])')
echo "random periodic: mvis prep ${R_PREP} s (${R_TETS} tets), CGAL periodic ${P_BUILD} s (${P_CELLS} cells), load $(cut -d' ' -f1 /proc/loadavg)"

$MVIS -q gen fcc --periodic --atoms "$ATOMS" -o "$W/f.dump"
sed 's/^ITEM: BOX BOUNDS pp pp pp$/ITEM: BOX BOUNDS ff ff ff/' "$W/f.dump" > "$W/ff.dump"
$MVIS -q import "$W/f.dump" -o "$W/f.h5" --crystal "$W/f.dump.crystal.toml"
$MVIS -q import "$W/ff.dump" -o "$W/ff.h5" --crystal "$W/f.dump.crystal.toml"
F_TETRA=$(secs $MVIS -q --threads "$THREADS" prep "$W/f.h5" --no-defects)
F_DEF=$(secs $MVIS -q --threads "$THREADS" prep "$W/f.h5")
FF_TETRA=$(secs $MVIS -q --threads "$THREADS" prep "$W/ff.h5" --no-defects)
FF_DEF=$(secs $MVIS -q --threads "$THREADS" prep "$W/ff.h5")
echo "fcc: periodic tetra ${F_TETRA} s + defects ${F_DEF} s; free faces tetra ${FF_TETRA} s + defects ${FF_DEF} s"

COMMIT=$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- . ':!bench' || echo "+dirty")
python3 - "$ATOMS" "$THREADS" "$R_PREP" "$R_TETS" "$P_BUILD" "$P_CELLS" "$F_TETRA" "$F_DEF" "$FF_TETRA" "$FF_DEF" "$COMMIT" <<'PY'
import sys, datetime
a, th, rp, rt, pb, pc, ft, fd, fft, ffd, commit = sys.argv[1:]
rp, pb, ft, fd, fft, ffd = map(float, (rp, pb, ft, fd, fft, ffd))
with open("bench/RESULTS.md", "a") as f:
    f.write(f"\n### Periodic cells, {int(a):,} atoms, {datetime.date.today()}, 2 cores, {th} threads, commit {commit}\n\n")
    f.write(f"Command: `bench/periodic_bench.sh --atoms {a} --threads {th}` (one run each, same run)\n\n")
    f.write("| figure | measured | target | |\n|---|---|---|---|\n")
    f.write(f"| periodic prep (tetra+surface, `--alpha none`) of random points vs CGAL Periodic_3_Delaunay_triangulation_3 sequential | {rp:.2f} s vs {pb:.2f} s = {pb / rp:.2f}x ({rt} tets vs {pc} cells) | >= 2x | {'meets' if pb / rp >= 2 else '**below target**'} |\n")
    f.write(f"| fcc periodic vs free faces: tetra+surface | {ft:.2f} s vs {fft:.2f} s = {ft / fft:.2f}x | - | overhead of periodicity |\n")
    f.write(f"| fcc periodic vs free faces: defects stage (prep with the mesh done) | {fd:.2f} s vs {ffd:.2f} s = {fd / ffd:.2f}x | - | overhead of periodicity |\n")
PY
