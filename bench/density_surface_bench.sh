#!/usr/bin/env bash
# Density surface benchmark (issue 23): `mvis prep --surface density` on the
# sponge and on an atom-probe .pos sample, the density surface's time (splat +
# OpenVDB volumeToMesh + canonical order + stage file) against the alpha
# surface's (the tetra+surface stages), both from the same `prep --json` of
# each run; medians of RUNS runs, every run from a store without a mesh.
# Usage: bench/density_surface_bench.sh [--runs R] [--threads T] [--ions N]
# MVIS_BIN=path uses that binary (bench/common.sh; default: the release build).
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
source bench/common.sh
bench_setup density_surface "sample,atoms,run,alpha_seconds,density_seconds,splat_seconds,mesh_seconds,alpha_triangles,density_triangles,load"

$MVIS -q gen sponge -o "$WORK/sponge.dump" --force
$MVIS -q import "$WORK/sponge.dump" -o "$WORK/sponge.h5" --force
# an atom-probe tip as readers_bench.sh makes it: ions in a cylinder (nm), ranged
make_apt_tip "$WORK/ions.pos" "$IONS" "$WORK/ions.rrng" 13.5,27.0,28.0,56.0,63.0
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
# the density stage's own time plus its checks before the tetra stage
# (the sample triangulations that measure the nearest-neighbour distance)
print(f"{name},{atoms},{run},{t['seconds']['total']},{d['seconds']['total'] + d['seconds']['check']},{d['seconds']['splat']},"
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
       "stage after them plus its checks before them (a sample triangulation measuring the nearest-neighbour "
       "distance), same run)\n\n",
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
