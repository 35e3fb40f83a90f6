#!/usr/bin/env bash
# Simplify benchmark (issue 20): the `simplify` stage of `mvis prep`.
#  1. Ratio per sample: simplified tets / full tets, for the colouring the
#     mesh is lossless for (defects: the paper's rule; species: an atom
#     channel), bricks of --brick-atoms atoms, and the cost of the frozen
#     brick faces: the same sample as one brick.
#  2. Stage throughput: atoms/s of the stage alone (prep --json
#     simplify.seconds.total) on a perfect fcc block of --atoms atoms.
#  3. Render time before/after, same scene, same run: `mvis render --mesh
#     full` against `--mesh simplified` (the default), median of --runs.
#
# Usage: bench/simplify_bench.sh [--sample-atoms N] [--atoms N] [--brick-atoms N] [--threads N] [--runs N]
#                                [--parts "ratios bricks throughput render"] [--mvis BIN]
# Prints tables and appends them to bench/RESULTS.md.
set -euo pipefail
cd "$(dirname "$0")/.."
SAMPLE_ATOMS=100000
ATOMS=1000000
BRICK=25000
THREADS=2
RUNS=3
MVIS=build/release/tools/mvis
PARTS="ratios bricks throughput render"
while [ $# -gt 0 ]; do
  case "$1" in
    --sample-atoms) SAMPLE_ATOMS="$2"; shift 2 ;;
    --atoms) ATOMS="$2"; shift 2 ;;
    --brick-atoms) BRICK="$2"; shift 2 ;;
    --threads) THREADS="$2"; shift 2 ;;
    --runs) RUNS="$2"; shift 2 ;;
    --mvis) MVIS="$2"; shift 2 ;;
    --parts) PARTS="$2"; shift 2 ;;
    *) echo "usage: bench/simplify_bench.sh [--sample-atoms N] [--atoms N] [--brick-atoms N] [--threads N] [--runs N] [--mvis BIN]" >&2; exit 1 ;;
  esac
done
WORK=$PWD/bench/work/simplify
mkdir -p "$WORK"
ROWS="$WORK/rows.txt"
: > "$ROWS"
json() { /usr/bin/python3 -c 'import json, sys
v = json.load(open(sys.argv[1]))
for k in sys.argv[2:]: v = v[k]
print(v)' "$@"; }

# store SAMPLE ATOMS BRICK: gen + import (the sample's crystal spec when it
# has one) + tetra/surface/defects; echoes the store path
store() {
  local s="$1" n="$2" b="$3" base="$WORK/$1-$2"
  [ -f "$base.dump" ] || $MVIS -q gen "$s" --atoms "$n" -o "$base.dump" --force
  local spec=()
  [ -f "$base.dump.crystal.toml" ] && spec=(--crystal "$base.dump.crystal.toml")
  rm -rf "$base-$b.h5" "$base-$b.h5.d"
  $MVIS -q import "$base.dump" -o "$base-$b.h5" --brick-atoms "$b" "${spec[@]}" --force
  $MVIS -q --threads "$THREADS" prep "$base-$b.h5"
  echo "$base-$b.h5"
}

# simplify STORE CHANNEL LABEL: runs the stage, appends "ratio" rows
simplify() {
  $MVIS -q --threads "$THREADS" prep "$1" --simplify --simplify-for "$2" --json > "$WORK/s.json"
  local full tets secs atoms
  full=$(json "$WORK/s.json" simplify full_tets)
  tets=$(json "$WORK/s.json" simplify tets)
  secs=$(json "$WORK/s.json" simplify seconds total)
  atoms=$($MVIS info --json "$1" | /usr/bin/python3 -c 'import json,sys; print(json.load(sys.stdin)["atoms"])')
  echo "ratio $3 $2 $atoms $full $tets $secs" >> "$ROWS"
}

part() { [[ " $PARTS " == *" $1 "* ]]; }

# 1. ratios
part ratios && for s in cu-line-defect nacl-cracked diamond-vacancy fcc; do
  st=$(store "$s" "$SAMPLE_ATOMS" "$BRICK")
  simplify "$st" defects "$s"
  simplify "$st" species "$s"
done
if part ratios; then
  st=$(store sponge "$SAMPLE_ATOMS" "$BRICK")
  simplify "$st" species sponge
fi
# the frozen brick faces' cost: the same samples as one brick
if part bricks; then
  for s in fcc cu-line-defect; do
    for ch in defects species; do
      st=$(store "$s" "$SAMPLE_ATOMS" "$((SAMPLE_ATOMS * 2))")
      simplify "$st" "$ch" "$s-one-brick"
    done
  done
fi

# 2. throughput on a perfect block
part throughput && st=$(store fcc "$ATOMS" "$((ATOMS / 8))")
part throughput && simplify "$st" defects "fcc-throughput"

# 3. render time, the same scene on both meshes, alternating runs: the
# dislocation coloured by species (the colouring that simplifies it)
part render && st=$(store cu-line-defect "$SAMPLE_ATOMS" "$BRICK")
part render && $MVIS -q --threads "$THREADS" prep "$st" --simplify --simplify-for species
part render && for r in $(seq "$RUNS"); do
  for m in full simplified; do
    $MVIS --threads "$THREADS" render "$st" -o "$WORK/r-$m.png" --size 800x600 --color-by species --mesh "$m" \
      --force > "$WORK/r.txt"
    sec=$(sed -n 's/^rendered .* in \([0-9.]*\) s:.*/\1/p' "$WORK/r.txt")
    echo "render $m $r $sec" >> "$ROWS"
  done
done
part render && /usr/bin/python3 - <<'PY' "$WORK/r-full.png" "$WORK/r-simplified.png" >> "$ROWS"
import sys, vtk
def px(p):
    r = vtk.vtkPNGReader(); r.SetFileName(p); r.Update()
    from vtk.util.numpy_support import vtk_to_numpy
    return vtk_to_numpy(r.GetOutput().GetPointData().GetScalars()).astype(int)
a, b = px(sys.argv[1]), px(sys.argv[2])
print("imgdiff", int(abs(a - b).max()))
PY

REV=$(git rev-parse --short HEAD)
TABLE=$(/usr/bin/python3 - "$ROWS" "$REV" "$SAMPLE_ATOMS" "$ATOMS" "$BRICK" "$THREADS" "$RUNS" "$PARTS" <<'PY'
import sys, statistics
rows, rev, sa, atoms, brick, threads, runs, parts = sys.argv[1:]
lines = [l.split() for l in open(rows)]
print(f"### Simplify stage (issue 20), commit {rev}, {threads} threads\n")
print(f"Command: `bench/simplify_bench.sh --sample-atoms {sa} --atoms {atoms} --brick-atoms {brick} --threads {threads} --runs {runs} --parts \"{parts}\"`\n")
print("| sample | lossless for | atoms | full tets | simplified tets | ratio | stage s | atoms/s |\n|---|---|---|---|---|---|---|---|")
for l in lines:
    if l[0] != "ratio": continue
    _, s, ch, n, full, tets, secs = l
    n, full, tets, secs = int(n), int(full), int(tets), float(secs)
    print(f"| {s} | {ch} | {n:,} | {full:,} | {tets:,} | {100 * tets / full:.1f} % | {secs:.2f} | {n / secs / 1e3:.0f} k |")
r = {m: [float(l[3]) for l in lines if l[0] == "render" and l[1] == m] for m in ("full", "simplified")}
d = [l for l in lines if l[0] == "imgdiff"]
if not r["full"]: sys.exit(0)
mf, ms = statistics.median(r["full"]), statistics.median(r["simplified"])
print(f"\nRender, cu-line-defect {int(sa):,} atoms, volume-surface 800x600 coloured by species, median of {runs} (alternating):\n")
print("| mesh | seconds (runs) | ratio to full |\n|---|---|---|")
print(f"| full | {mf:.2f} ({', '.join(f'{x:.2f}' for x in r['full'])}) | 1 |")
print(f"| simplified | {ms:.2f} ({', '.join(f'{x:.2f}' for x in r['simplified'])}) | {ms / mf:.2f} |")
if d: print(f"\nLargest pixel difference between the two images: {d[0][1]}/255")
PY
)
echo "$TABLE"
printf '\n%s\n' "$TABLE" >> bench/RESULTS.md
