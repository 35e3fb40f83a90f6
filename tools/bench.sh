#!/usr/bin/env bash
# The benchmark suite: where mvis stands against the paper (its Table 1),
# against the tools a scientist would use instead (CGAL, VTK, LAMMPS, ASE,
# measured in the same run on the same inputs) and as the sample grows.
#
# Usage: tools/bench.sh [--quick|--full] [--threads N]
#   (default) the paper's Table 1 at the paper's sizes (medians of 3 runs),
#             the scaling series at 1M, 4M and 16M atoms, the LAMMPS
#             accuracy validation of the defects stage;
#   --quick   a smoke run (target: 5 minutes on 2 cores): Table 1 at 1/8 of
#             the paper's sizes, the series at 250k and 1M, peers at 250k;
#   --full    the default plus the 64M-atom series (target: 60 minutes),
#             each step stopped (and recorded as stopped) after 900 s; it
#             needs about 30 GB free in bench/work/.
# Installs what is missing (tools/setup-deps.sh), builds the release
# preset, writes bench/results/{table1,scaling,defects_validation}.csv and
# the plots bench/results/{table1,scaling}.png, and appends dated tables
# (cores, threads, commit, commands) to bench/RESULTS.md. Inputs generated
# for the series are kept in bench/work/inputs/ (the generator is not what
# is measured; delete the folder to regenerate them).
set -euo pipefail
cd "$(dirname "$0")/.."

MODE=default
THREADS=$(nproc)
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) MODE=quick; shift ;;
    --full) MODE=full; shift ;;
    --threads) THREADS="$2"; shift 2 ;;
    -h|--help) sed -n '2,20p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "tools/bench.sh: unknown option '$1' (usage: tools/bench.sh [--quick|--full] [--threads N])" >&2; exit 1 ;;
  esac
done

if [ "$MODE" = full ]; then
  mkdir -p bench/work
  FREE_GB=$(( $(df -Pk bench/work | awk 'NR == 2 {print $4}') / 1024 / 1024 ))
  [ "$FREE_GB" -ge 30 ] || { echo "tools/bench.sh: --full needs about 30 GB free in bench/work/ (the 64M-atom dumps and stores); $FREE_GB GB free" >&2; exit 1; }
fi
tools/setup-deps.sh
cmake --preset release >/dev/null
cmake --build --preset release -j "$(nproc)" >/dev/null

START=$(date +%s)
COMMIT=$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- . ':!bench' || echo "+dirty")
# targets: quick 5 min, full 60 min; the default has none of its own (it is
# the full run without 64M, so it is held to the full run's 60 min)
BUDGET=$([ "$MODE" = quick ] && echo 300 || echo 3600)
{
  echo
  echo "## Benchmark suite ($MODE), $(date -u +%F), $(nproc) cores, $THREADS threads, commit $COMMIT"
  echo
  echo "Command: \`tools/bench.sh $([ "$MODE" = default ] || echo "--$MODE ")--threads $THREADS\`; the sections below are its parts, in order."
} >> bench/RESULTS.md

case "$MODE" in
  quick)
    bench/table1.sh --quick --threads "$THREADS"
    bench/scaling.sh --quick --threads "$THREADS"
    ;;
  default)
    bench/table1.sh --threads "$THREADS"
    bench/scaling.sh --threads "$THREADS"
    bench/defects_validation.sh
    ;;
  full)
    bench/table1.sh --threads "$THREADS"
    bench/scaling.sh --full --step-limit 900 --threads "$THREADS"
    bench/defects_validation.sh
    ;;
esac

ELAPSED=$(( $(date +%s) - START ))
VERDICT=$([ "$ELAPSED" -le "$BUDGET" ] && echo "within" || echo "**over**")
{
  echo
  echo "Suite ($MODE) took $((ELAPSED / 60)) min $((ELAPSED % 60)) s, $VERDICT $([ "$MODE" = default ] && echo "the full run's" || echo its) target of $((BUDGET / 60)) min."
} | tee -a bench/RESULTS.md
