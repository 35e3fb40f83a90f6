#!/usr/bin/env bash
# Scaling series: `random` and `fcc` (with the defects stage) at growing
# atom counts. For each: `mvis import` of a LAMMPS text dump, `mvis prep`
# with its phases (sample, bricks, merge of tetra+surface; the defects
# stage) and a volume-surface render at W x H, each with its time per atom
# and peak RSS, so the growth of the cost per atom and the flatness of the
# memory can be read off (bench/report.py plots both against the atom
# count). Peers on the same inputs in the same run:
#   - CGAL's global Delaunay, parallel and sequential (bench/
#     cgal_delaunay_peer), against the tetra+surface stage;
#   - LAMMPS `rerun` + `compute cna/atom` on the fcc dump, against the
#     defects stage;
#   - `ase.io.read` of the same dump, against `mvis import`;
#   - VTK's vtkUnstructuredGridVolumeRayCastMapper on the exported mesh of
#     the smallest fcc store (volume only, the same scene), against
#     `mvis render --no-surface`.
# Peers run at the sizes in PEER_SIZES (the sequential peers would take
# longer than the whole series above a few million atoms).
#
# Usage: bench/scaling.sh [--quick|--full] [--runs N] [--threads N] [--sizes "N1 N2"] [--step-limit S] [--append] [--no-peers] [--no-render] [--series "random fcc"]
#   default: 1M 4M 16M; --full adds 64M; --quick: 250k and 1M at 960x540.
#   --no-render: import and prep only. --series: which series (both by default).
#   --no-peers: only mvis (the peers run at the first size of --sizes).
#   --append: add the rows to the last run's bench/results/scaling.csv (a
#   size measured later joins the same tables and plots).
#   --step-limit S: stop a step after S seconds (SIGTERM: mvis removes its
#   temporary files) and record it as stopped; the steps that need its
#   output are skipped for that size.
# Writes bench/results/scaling.csv and appends a table to bench/RESULTS.md.
set -euo pipefail
cd "$(dirname "$0")/.."

ARGV="$*"
RUNS=3
THREADS=2
SIZES="1000000 4000000 16000000"
PEER_SIZES="1000000"
W=1920; H=1080
MEM=4G
STEP_LIMIT=0
APPEND=0
NO_RENDER=0
SERIES="random fcc"
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) RUNS=1; SIZES="250000 1000000"; PEER_SIZES="250000"; W=960; H=540; shift ;;
    --full) SIZES="1000000 4000000 16000000 64000000"; shift ;;
    --runs) RUNS="$2"; shift 2 ;;
    --threads) THREADS="$2"; shift 2 ;;
    --sizes) SIZES="$2"; PEER_SIZES="${2%% *}"; shift 2 ;;
    --step-limit) STEP_LIMIT="$2"; shift 2 ;;
    --append) APPEND=1; shift ;;
    --no-peers) PEER_SIZES=""; shift ;;
    --no-render) NO_RENDER=1; shift ;;
    --series) SERIES="$2"; shift 2 ;;
    *) echo "usage: bench/scaling.sh [--quick|--full] [--runs N] [--threads N] [--sizes \"N1 N2\"] [--step-limit S] [--append] [--no-peers] [--no-render] [--series \"random fcc\"]" >&2; exit 1 ;;
  esac
done
command -v xvfb-run >/dev/null || { echo "xvfb-run not found: run tools/setup-deps.sh" >&2; exit 1; }
command -v lmp >/dev/null || { echo "lmp (LAMMPS) not found: run tools/setup-deps.sh" >&2; exit 1; }

source bench/common.sh
[ "$APPEND" = 1 ] && [ -f bench/results/scaling.csv ] && cp bench/results/scaling.csv bench/work/scaling.csv.keep
bench_setup scaling "series,atoms,step,run,seconds,peak_rss_kb,extra"
if [ "$APPEND" = 1 ] && [ -f bench/work/scaling.csv.keep ]; then mv bench/work/scaling.csv.keep "$CSV"; fi
PEER=build/release/bench/cgal_delaunay_peer
INPUTS=bench/work/inputs  # generated dumps, kept between runs (the generator is not what is measured)
mkdir -p "$INPUTS"

# row SERIES N STEP RUN SECONDS RSS_KB EXTRA
row() { echo "$1,$2,$3,$4,$5,$6,$7" >> "$CSV"; echo "$1 $2 $3 run $4: $5 s, peak RSS $(($6 / 1024)) MiB ${7:+($7)}"; }
# timed SERIES N STEP RUN COMMAND...: one run (timed_run), its row
# (returns 1 when the step hit --step-limit: it is recorded as stopped)
timed() {
  local s="$1" n="$2" step="$3" r="$4"; shift 4
  if ! timed_run "$@"; then
    row "$s" "$n" "$step" "$r" "$T" "$RSS" "stopped at the $STEP_LIMIT s step limit"
    return 1
  fi
  row "$s" "$n" "$step" "$r" "$T" "$RSS" "${FRAME:+frame $FRAME}"
}
is_peer_size() { case " $PEER_SIZES " in *" $1 "*) return 0 ;; esac; return 1; }

for S in $SERIES; do
  for N in $SIZES; do
    DUMP="$INPUTS/${S}_$N.dump"
    [ -f "$DUMP" ] || $MVIS -q gen "$S" --atoms "$N" --seed 1 -o "$DUMP"
    CRYSTAL=(); COLOR=(--color-by species)  # random: no crystal, so no defect values to colour by
    [ "$S" = fcc ] && { CRYSTAL=(--crystal "$DUMP.crystal.toml"); COLOR=(); }
    STORE="$WORK/${S}_$N.h5"
    # runs: all at 1M and below, one above (a 64M series is an hour)
    R=$RUNS; [ "$N" -gt 1000000 ] && R=1
    cat "$DUMP" > /dev/null  # the page cache holds the dump for every reader alike
    OK=1
    for r in $(seq "$R"); do
      timed "$S" "$N" import "$r" $MVIS -q --threads "$THREADS" --mem "$MEM" import "$DUMP" -o "$STORE" "${CRYSTAL[@]}" --force || { OK=0; break; }
    done
    [ "$OK" = 1 ] || continue
    cp "$STORE" "$STORE.fresh"
    for r in $(seq "$R"); do
      cp "$STORE.fresh" "$STORE"
      timed "$S" "$N" prep "$r" $MVIS --threads "$THREADS" --mem "$MEM" prep "$STORE" --json || { OK=0; break; }
      /usr/bin/python3 - "$WORK/out.txt" "$S" "$N" "$r" "$RSS" >> "$CSV" <<'PY'
import json, sys
j = json.load(open(sys.argv[1])); s, n, r, rss = sys.argv[2:6]
t = j["tetra_surface"]
for k in ("sample", "bricks", "merge"):
    print(f"{s},{n},prep tetra+surface: {k},{r},{t['seconds'][k]:.3f},{rss},")
print(f"{s},{n},prep tetra+surface,{r},{t['seconds']['total']:.3f},{rss},tets {t['tets']}")
ts = t["task_seconds"]
print(f"{s},{n},prep tetra+surface task seconds,{r},{sum(ts.values()):.3f},{rss},"
      f"load {ts['load']:.2f} delaunay {ts['delaunay']:.2f} cells {ts['cells_surface']:.2f} write {ts['write']:.2f}")
if "defects" in j:
    d = j["defects"]["seconds"]
    print(f"{s},{n},prep defects,{r},{d['total']:.3f},{rss},")
PY
    done
    rm -f "$STORE.fresh"
    rm -rf "$STORE.prep"
    [ "$OK" = 1 ] || { rm -f "$STORE"; continue; }
    for r in $(seq "$R"); do
      [ "$NO_RENDER" = 1 ] && break
      timed "$S" "$N" "render volume-surface" "$r" $MVIS --threads "$THREADS" --mem "$MEM" render "$STORE" \
        -o "$WORK/render.png" --mode volume-surface --size ${W}x${H} "${COLOR[@]}" --force || break
    done
    mkdir -p "$WORK/images"
    [ -f "$WORK/render.png" ] && cp "$WORK/render.png" "$WORK/images/${S}-$N.png"

    if is_peer_size "$N"; then
      for r in $(seq "$RUNS"); do
        timed "$S" "$N" "peer: ase.io.read" "$r" /usr/bin/python3 -c \
          "import sys; from ase.io import read; read(sys.argv[1], format='lammps-dump-text')" "$DUMP"
      done
      for mode in parallel sequential; do
        for r in $(seq "$RUNS"); do
          timed "$S" "$N" "peer: CGAL $mode" "$r" $PEER "$STORE" "$mode" "$THREADS"
          build=$(/usr/bin/python3 -c 'import json,sys; j=json.load(open(sys.argv[1])); print(j["build_s"], j["cells"])' "$WORK/out.txt")
          sed -i "\$s/,\$/,build_s ${build% *} cells ${build#* }/" "$CSV"
        done
      done
      if [ "$S" = fcc ]; then
        lammps_cna_input "$DUMP" "$WORK/cna.out" "$WORK/in.cna"
        for r in $(seq "$RUNS"); do
          timed "$S" "$N" "peer: LAMMPS compute cna/atom" "$r" lmp -log none -screen none -in "$WORK/in.cna"
        done
        # defects alone (the tetra stage is done): the multipliers change so it recomputes
        for r in $(seq "$RUNS"); do
          timed "$S" "$N" "prep defects only" "$r" $MVIS -q --threads "$THREADS" prep "$STORE" --defect-multipliers "1,1,1.$r"
        done
        # VTK volume ray caster on the exported mesh, the same scene (volume only)
        vtk_scene "$STORE" defect_scalar 0 0.6
        for r in $(seq "$RUNS"); do
          timed "$S" "$N" "render volume (VTK scene)" "$r" $MVIS --threads "$THREADS" render "$STORE" -o "$WORK/mvis.png" \
            --scene "$WORK/scene.toml" --force
        done
        $MVIS -q export "$STORE" --to vtu -o "$WORK/mesh.vtu" --force
        timed_run xvfb-run -a -s "-screen 0 ${W}x${H}x24" \
          /usr/bin/python3 bench/vtk_volume_peer.py "$WORK/mesh.vtu" "$WORK/scene.json" "$WORK/vtk.png" "$RUNS"
        diff=$(image_rmse "$WORK/mvis.png" "$WORK/vtk.png")
        /usr/bin/python3 - "$WORK/out.txt" "$S" "$N" "$RSS" "$diff" >> "$CSV" <<'PY'
import json, sys
j = json.load(open(sys.argv[1])); s, n, rss, diff = sys.argv[2:6]
print(f"{s},{n},peer: VTK first frame,1,{j['setup_s']:.3f},{rss},rmse {diff}")
for i, f in enumerate(j["frames"]):
    print(f"{s},{n},peer: VTK frame,{i + 1},{f:.3f},{rss},rmse {diff}")
PY
        cp "$WORK/mvis.png" bench/results/scaling-vtk-scene-mvis.png
        cp "$WORK/vtk.png" bench/results/scaling-vtk-scene-vtk.png
        rm -f "$WORK/mesh.vtu" "$WORK/cna.out"
      fi
    fi
    rm -f "$STORE" "$WORK/render.png" "$WORK"/*.scene.toml
  done
done

COMMIT=$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- . ':!bench' || echo "+dirty")
/usr/bin/python3 bench/report.py scaling "$CSV" --commit "$COMMIT" --runs "$RUNS" --threads "$THREADS" \
  --size "${W}x${H}" --command "bench/scaling.sh $ARGV" | tee -a bench/RESULTS.md
