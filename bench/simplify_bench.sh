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
#  4. (part "flat") --simplify-flat LO:HI (--flat, default 0:0.249) on
#     cu-line-defect and nacl-cracked: the ratios by the defect formula and
#     by defect_scalar, without and with the interval, and the render
#     (volume-surface 800x600, defect_scalar through a map flat below 0.25:
#     a constant colour, and clear as in bench/clear_skip_bench.sh) on the
#     full and the simplified mesh, CPU seconds (user + sys) and wall,
#     median of --runs alternating, and the largest pixel difference.
#
# Usage: bench/simplify_bench.sh [--sample-atoms N] [--atoms N] [--brick-atoms N] [--threads N] [--runs N]
#                                [--parts "ratios bricks throughput render flat"] [--flat LO:HI] [--mvis BIN]
# Prints tables and appends them to bench/RESULTS.md.
set -euo pipefail
cd "$(dirname "$0")/.."
SAMPLE_ATOMS=100000
ATOMS=1000000
BRICK=25000
THREADS=2
RUNS=3
MVIS=build/release/tools/mvis
PARTS="ratios bricks throughput render flat"
FLAT=0:0.249
while [ $# -gt 0 ]; do
  case "$1" in
    --sample-atoms) SAMPLE_ATOMS="$2"; shift 2 ;;
    --atoms) ATOMS="$2"; shift 2 ;;
    --brick-atoms) BRICK="$2"; shift 2 ;;
    --threads) THREADS="$2"; shift 2 ;;
    --runs) RUNS="$2"; shift 2 ;;
    --mvis) MVIS="$2"; shift 2 ;;
    --parts) PARTS="$2"; shift 2 ;;
    --flat) FLAT="$2"; shift 2 ;;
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

# simplify STORE CHANNEL LABEL [FLAT]: runs the stage (with --simplify-flat
# FLAT when given), appends "ratio" rows
simplify() {
  local flat=()
  [ -n "${4:-}" ] && flat=(--simplify-flat "$4")
  $MVIS -q --threads "$THREADS" prep "$1" --simplify --simplify-for "$2" "${flat[@]}" --json > "$WORK/s.json"
  local full tets secs atoms
  full=$(json "$WORK/s.json" simplify full_tets)
  tets=$(json "$WORK/s.json" simplify tets)
  secs=$(json "$WORK/s.json" simplify seconds total)
  atoms=$($MVIS info --json "$1" | /usr/bin/python3 -c 'import json,sys; print(json.load(sys.stdin)["atoms"])')
  echo "ratio $3 $2${4:+,flat=$4} $atoms $full $tets $secs" >> "$ROWS"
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

# 4. --simplify-flat: ratios, and the render under maps flat over it
cat > "$WORK/flat-colour.toml" <<'EOF'
[volume]
color_by = "defect_scalar"
colormap_entries = [[0.0, 0.2, 0.3, 0.5, 0.004], [0.25, 0.2, 0.3, 0.5, 0.004], [0.35, 1.0, 0.6, 0.0, 0.05], [1.0, 1.0, 0.0, 0.0, 0.2]]
EOF
cat > "$WORK/flat-clear.toml" <<'EOF'
[volume]
color_by = "defect_scalar"
colormap_entries = [[0.0, 0.2, 0.3, 0.5, 0.0], [0.25, 0.2, 0.3, 0.5, 0.0], [0.35, 1.0, 0.6, 0.0, 0.05], [1.0, 1.0, 0.0, 0.0, 0.2]]
EOF
imgdiff() { /usr/bin/python3 -c 'import sys
from PIL import Image
import numpy as np
a, b = (np.asarray(Image.open(p)).astype(int) for p in sys.argv[1:])
print(int(abs(a - b).max()))' "$1" "$2"; }
part flat && for s in cu-line-defect nacl-cracked; do
  st=$(store "$s" "$SAMPLE_ATOMS" "$BRICK")
  simplify "$st" defects "$s"
  simplify "$st" defects "$s" "$FLAT"
  simplify "$st" defect_scalar "$s"
  simplify "$st" defect_scalar "$s" "$FLAT"  # left in the store for the renders
  for map in colour clear; do
    for r in $(seq "$RUNS"); do
      for m in full simplified; do
        /usr/bin/time -f "%e %U %S" -o "$WORK/time.txt" $MVIS --threads "$THREADS" render "$st" \
          -o "$WORK/f-$m.png" --size 800x600 --scene "$WORK/flat-$map.toml" --mesh "$m" --force > "$WORK/r.txt"
        grep -q ", $m mesh" "$WORK/r.txt" || { echo "render --mesh $m drew another mesh: $(cat "$WORK/r.txt")" >&2; exit 1; }
        read -r wall u sy < "$WORK/time.txt"
        echo "flatrender $s $map $m $r $wall $(awk "BEGIN{print $u + $sy}")" >> "$ROWS"
      done
    done
    echo "flatdiff $s $map $(imgdiff "$WORK/f-full.png" "$WORK/f-simplified.png")" >> "$ROWS"
    mkdir -p bench/results && cp "$WORK/f-simplified.png" "bench/results/simplify-flat-$s-$map.png"
  done
done

REV=$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- . ':!bench' || echo "+dirty")
LOAD="$(cut -d' ' -f1-3 /proc/loadavg)"
TABLE=$(/usr/bin/python3 - "$ROWS" "$REV" "$SAMPLE_ATOMS" "$ATOMS" "$BRICK" "$THREADS" "$RUNS" "$PARTS" "$FLAT" "$LOAD" <<'PY'
import sys, statistics
rows, rev, sa, atoms, brick, threads, runs, parts, flat, load = sys.argv[1:]
lines = [l.split() for l in open(rows)]
print(f"### Simplify stage (issue 20), commit {rev}, {threads} threads\n")
print(f"Command: `bench/simplify_bench.sh --sample-atoms {sa} --atoms {atoms} --brick-atoms {brick} --threads {threads} --runs {runs} --parts \"{parts}\" --flat {flat}`; load average {load}\n")
print("| sample | lossless for | atoms | full tets | simplified tets | ratio | stage s | atoms/s |\n|---|---|---|---|---|---|---|---|")
for l in lines:
    if l[0] != "ratio": continue
    _, s, ch, n, full, tets, secs = l
    n, full, tets, secs = int(n), int(full), int(tets), float(secs)
    print(f"| {s} | {ch} | {n:,} | {full:,} | {tets:,} | {100 * tets / full:.1f} % | {secs:.2f} | {n / secs / 1e3:.0f} k |")
fr = [l for l in lines if l[0] == "flatrender"]
if fr:
    print(f"\nRender with --simplify-flat {flat} (defect_scalar through a map flat below 0.25: `colour` a constant colour, `clear` fully transparent), volume-surface 800x600, CPU seconds (user + sys) and wall, median of {runs} (alternating):\n")
    print("| sample | map | full CPU s | simplified CPU s | CPU ratio | full wall s | simplified wall s | largest pixel difference |\n|---|---|---|---|---|---|---|---|")
    diff = {(l[1], l[2]): l[3] for l in lines if l[0] == "flatdiff"}
    for key in dict.fromkeys((l[1], l[2]) for l in fr):
        med = {}
        for m in ("full", "simplified"):
            rs = [l for l in fr if (l[1], l[2]) == key and l[3] == m]
            med[m] = (statistics.median(float(l[6]) for l in rs), statistics.median(float(l[5]) for l in rs))
        print(f"| {key[0]} | {key[1]} | {med['full'][0]:.2f} | {med['simplified'][0]:.2f} | {med['simplified'][0] / med['full'][0]:.2f} | {med['full'][1]:.2f} | {med['simplified'][1]:.2f} | {diff.get(key, '?')}/255 |")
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
