#!/usr/bin/env bash
# The paper's Table 1 (MaterialVis, Table 1: preprocessing and rendering
# times of each dataset, in ms, on a 3.2 GHz quad-core with a GTX 560).
# For each of the ten generator samples at the paper's size: `mvis import`
# (with the sample's crystal spec), `mvis prep` (tetra + surface, and the
# defects stage where a spec exists) and `mvis render` in each of the five
# modes at 1024x768. Each render is timed twice: the renderer's own frame
# time (the "in X s" of its report: reading the bricks it needs from the
# store, rendering, writing the PNG) and the whole command under
# /usr/bin/time (process start, store open, GL context and shader JIT for
# the GL modes). The paper's figures are interactive frames with the data
# already in memory (on the GPU for the GL modes), so the frame time is
# the closer match; both are shown.
#
# Usage: bench/table1.sh [--quick] [--runs N] [--threads N] [--samples "A B"]
#   --quick: one run, samples at 1/8 of the paper's size (the ratios to the
#            paper are then not comparable and are not printed).
# Writes bench/results/table1.csv and appends a table to bench/RESULTS.md.
set -euo pipefail
cd "$(dirname "$0")/.."

ARGV="$*"
RUNS=3
THREADS=2
QUICK=0
SAMPLES="nacl-cracked cu-line-defect diamond-vacancy diamond-a-centers graphite-slided pd-hydrogen cacuo2-spiral sponge qdot qdot-alloy"
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) QUICK=1; RUNS=1; shift ;;
    --runs) RUNS="$2"; shift 2 ;;
    --threads) THREADS="$2"; shift 2 ;;
    --samples) SAMPLES="$2"; shift 2 ;;
    *) echo "usage: bench/table1.sh [--quick] [--runs N] [--threads N] [--samples \"A B\"]" >&2; exit 1 ;;
  esac
done

source bench/common.sh
bench_setup table1 "sample,atoms,step,run,seconds,frame_seconds,peak_rss_kb"

# paper atoms of each sample (from `mvis gen --help`), for the quick sizes
declare -A PAPER_ATOMS=([nacl-cracked]=25725 [cu-line-defect]=173677 [diamond-vacancy]=44982
  [diamond-a-centers]=45005 [graphite-slided]=66576 [pd-hydrogen]=137549 [cacuo2-spiral]=199764
  [sponge]=534841 [qdot]=86338 [qdot-alloy]=125595)

# timed SAMPLE ATOMS STEP RUN COMMAND...: one timed run, its row in the CSV;
# the frame time is the "in X s" of mvis render's report (empty otherwise)
timed() {
  local s="$1" n="$2" step="$3" r="$4"; shift 4
  timed_run "$@"
  echo "$s,$n,$step,$r,$T,$FRAME,$RSS" >> "$CSV"
  echo "$s $step run $r: $T s${FRAME:+ (frame $FRAME s)}, peak RSS $((RSS / 1024)) MiB"
}

for S in $SAMPLES; do
  ARGS=()
  [ "$QUICK" = 1 ] && ARGS=(--atoms $(( ${PAPER_ATOMS[$S]} / 8 )))
  case "$S" in qdot|qdot-alloy) [ "$QUICK" = 1 ] && ARGS=(--atoms 200000) ;; esac  # reduced below
  $MVIS -q gen "$S" "${ARGS[@]}" -o "$WORK/$S.gen.h5" --force
  IMPORT=()
  [ -f "$WORK/$S.gen.crystal.toml" ] && IMPORT=(--crystal "$WORK/$S.gen.crystal.toml")
  # the quantum dots: the paper masked As and reduced the full sample
  # (boundary atoms and a uniform sample of the rest) to 86,338 and 125,595
  # atoms; these --reduce settings give 86,480 and 125,946. Without As the
  # zinc-blende spec no longer fits, so no defects stage: coloured by species.
  case "$S" in
    qdot) IMPORT=(--mask As --reduce "3.0:$([ "$QUICK" = 1 ] && echo 0.004 || echo 0.033)") ;;
    qdot-alloy) IMPORT=(--mask As --reduce "3.0:$([ "$QUICK" = 1 ] && echo 0.01 || echo 0.07)") ;;
  esac
  for r in $(seq "$RUNS"); do
    timed "$S" 0 import "$r" $MVIS -q import "$WORK/$S.gen.h5" -o "$WORK/$S.fresh.h5" "${IMPORT[@]}" --force
  done
  N=$(info_field "$WORK/$S.fresh.h5" atoms)
  sed -i "s/^$S,0,/$S,$N,/" "$CSV"
  for r in $(seq "$RUNS"); do
    cp "$WORK/$S.fresh.h5" "$WORK/$S.h5"
    timed "$S" "$N" prep "$r" $MVIS --threads "$THREADS" prep "$WORK/$S.h5" --json
    cp "$WORK/out.txt" "$WORK/$S.prep.json"
  done
  # the phases of the last prep run (tetra+surface, defects) as rows too
  /usr/bin/python3 - "$WORK/$S.prep.json" "$S" "$N" >> "$CSV" <<'PY'
import json, sys
j = json.load(open(sys.argv[1])); s, n = sys.argv[2], sys.argv[3]
print(f"{s},{n},prep tetra+surface,1,{j['tetra_surface']['seconds']['total']:.3f},,")
if "defects" in j:
    print(f"{s},{n},prep defects,1,{j['defects']['seconds']['total']:.3f},,")
PY
  for MODE in volume-surface volume surface xray atoms; do
    for r in $(seq "$RUNS"); do
      timed "$S" "$N" "render $MODE" "$r" $MVIS --threads "$THREADS" render "$WORK/$S.h5" \
        -o "$WORK/$S-$MODE.png" --mode "$MODE" --size 1024x768 --azimuth 20 --force
    done
  done
  mkdir -p "$WORK/images"  # the frames, for a look (not committed: 50 images)
  for MODE in volume-surface volume surface xray atoms; do cp "$WORK/$S-$MODE.png" "$WORK/images/$S-$MODE.png"; done
  rm -rf "$WORK/$S".* "$WORK/$S"-*.png "$WORK/$S"-*.toml
done

COMMIT=$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- . ':!bench' || echo "+dirty")
/usr/bin/python3 bench/report.py table1 "$CSV" --commit "$COMMIT" --runs "$RUNS" --threads "$THREADS" \
  --quick "$QUICK" --command "bench/table1.sh $ARGV" | tee -a bench/RESULTS.md
