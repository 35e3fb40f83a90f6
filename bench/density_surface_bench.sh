#!/usr/bin/env bash
# Density surface benchmark (issue 23): `mvis prep --surface density` on the
# sponge and on an atom-probe .pos sample, the density surface's time (splat +
# OpenVDB volumeToMesh + canonical order + stage file) against the alpha
# surface's (the tetra+surface stages), both from the same `prep --json` of
# each run; medians of RUNS runs, every run from a store without a mesh.
# Usage: bench/density_surface_bench.sh [--runs R] [--threads T] [--ions N]
# MVIS=path overrides the binary (default: the release preset's).
# Appends a table to bench/RESULTS.md.
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=3
THREADS=2
IONS=500000
while [ $# -gt 0 ]; do
  case "$1" in
    --runs) RUNS="$2"; shift 2 ;;
    --threads) THREADS="$2"; shift 2 ;;
    --ions) IONS="$2"; shift 2 ;;
    *) echo "usage: bench/density_surface_bench.sh [--runs R] [--threads T] [--ions N]" >&2; exit 1 ;;
  esac
done
if [ -z "${MVIS:-}" ]; then
  cmake --preset release >/dev/null
  cmake --build --preset release -j "$(nproc)" --target mvis mvis_openvdb >/dev/null
  MVIS=build/release/tools/mvis
fi
WORK=bench/work/density_surface
CSV=bench/results/density_surface.csv
mkdir -p "$WORK" bench/results
echo "sample,atoms,run,alpha_seconds,density_seconds,splat_seconds,mesh_seconds,alpha_triangles,density_triangles,load" > "$CSV"

$MVIS -q gen sponge -o "$WORK/sponge.dump" --force
$MVIS -q import "$WORK/sponge.dump" -o "$WORK/sponge.h5" --force
# an atom-probe tip as readers_bench.sh makes it: ions in a cylinder (nm), ranged
/usr/bin/python3 - "$WORK/ions.pos" "$IONS" "$WORK/ions.rrng" <<'PY'
import sys, numpy as np
path, n, rr = sys.argv[1], int(sys.argv[2]), sys.argv[3]
rng = np.random.default_rng(1)
a = np.empty((n, 4), dtype=">f4")
r = 40 * np.sqrt(rng.random(n)); t = 2 * np.pi * rng.random(n)
a[:, 0] = r * np.cos(t); a[:, 1] = r * np.sin(t); a[:, 2] = 200 * rng.random(n)
a[:, 3] = rng.choice([13.5, 27.0, 28.0, 56.0, 63.0], n) + rng.normal(0, 0.05, n)
a.tofile(path)
open(rr, "w").write("[Ions]\nNumber=3\nIon1=Al\nIon2=Fe\nIon3=Cu\n[Ranges]\nNumber=5\n"
  "Range1=13.3 13.7 Vol:0.01 Al:1 Color:CCCCCC\nRange2=26.8 27.2 Vol:0.01 Al:1 Color:CCCCCC\n"
  "Range3=27.8 28.2 Vol:0.01 Fe:1 Color:FF0000\nRange4=55.8 56.2 Vol:0.01 Fe:1 Color:FF0000\n"
  "Range5=62.8 63.2 Vol:0.01 Cu:1 Color:C88033\n")
PY
$MVIS -q import "$WORK/ions.pos" --ranges "$WORK/ions.rrng" -o "$WORK/apt.h5" --force

for r in $(seq "$RUNS"); do
  for name in sponge apt; do
    rm -rf "$WORK/$name.h5.d" "$WORK/$name.h5.prep"
    $MVIS -q --threads "$THREADS" prep "$WORK/$name.h5" --no-defects --surface density --json > "$WORK/out.json"
    load=$(cut -d' ' -f1 /proc/loadavg)
    /usr/bin/python3 - "$WORK/out.json" "$name" "$r" "$load" "$($MVIS info "$WORK/$name.h5" --json)" >> "$CSV" <<'PY'
import json, sys
j = json.load(open(sys.argv[1])); name, run, load, info = sys.argv[2:]
t, d = j["tetra_surface"], j["density_surface"]
atoms = json.loads(info)["atoms"]
print(f"{name},{atoms},{run},{t['seconds']['total']},{d['seconds']['total']},{d['seconds']['splat']},"
      f"{d['seconds']['mesh']},{t['surface_triangles']},{d['triangles']},{load}")
PY
    tail -1 "$CSV"
  done
done

COMMIT=$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- . ':!bench' || echo "+dirty")
CMD="bench/density_surface_bench.sh --runs $RUNS --threads $THREADS --ions $IONS"
/usr/bin/python3 - "$CSV" "$COMMIT" "$CMD" "$THREADS" "$MVIS" <<'PY'
import csv, datetime, statistics, sys
path, commit, cmd, threads, mvis = sys.argv[1:]
rows = list(csv.DictReader(open(path)))
out = [f"\n### Density surface vs alpha surface, {datetime.date.today()}, 2 cores, {threads} threads, commit {commit}\n\n",
       f"Command: `{cmd}` (binary {mvis}; medians of the runs; each run `prep --surface density --json` on a store "
       "without a mesh: the alpha column is the tetra+surface stages, the density column the density surface "
       "stage after them, same run)\n\n",
       "| sample | atoms | alpha surface (tetra+surface) | density surface (splat / mesh+store) | density / alpha | "
       "triangles alpha / density | load (1 min) |\n", "|---|---|---|---|---|---|---|\n"]
for name in dict.fromkeys(r["sample"] for r in rows):
    v = [r for r in rows if r["sample"] == name]
    med = lambda k: statistics.median(float(r[k]) for r in v)
    a, d = med("alpha_seconds"), med("density_seconds")
    out.append(f"| {name} | {int(v[0]['atoms']):,} | {a:.2f} s | {d:.2f} s ({med('splat_seconds'):.2f} / "
               f"{med('mesh_seconds'):.2f}) | {d / a:.2f}× | {int(v[0]['alpha_triangles']):,} / "
               f"{int(v[0]['density_triangles']):,} | {', '.join(r['load'] for r in v)} |\n")
open("bench/RESULTS.md", "a").write("".join(out))
print("".join(out))
PY
