#!/usr/bin/env bash
# Empty-space skip of the CPU volume renderer (issue 23, item 3): the
# volume-surface render with the tets the transfer function makes fully
# transparent left out of the set-up (the default) against the same render
# with every tet set up (--no-clear-skip), same store, camera and scene,
# interleaved in the same run; CPU seconds (user + sys) and wall, medians of
# RUNS, and whether the two images are byte-identical.
#  - cu-line-defect, N atoms, coloured by defect_scalar through a colour map
#    that is clear below 0.25 (the strained crystal unseen, the core shown);
#  - diamond-vacancy, N atoms, the defect formula with a clear base colour
#    (perfect crystal unseen, the vacancies shown);
#  - cu-line-defect with the default colouring (nothing is clear: the
#    skip's cost when it cannot help).
# Usage: bench/clear_skip_bench.sh [--atoms N] [--runs R] [--threads T] [--size WxH]
# MVIS_BIN=PATH uses that binary instead of building the release preset.
# Appends a table to bench/RESULTS.md and writes bench/results/clear_skip.csv.
set -euo pipefail
cd "$(dirname "$0")/.."
ATOMS=190000
RUNS=3
THREADS=2
SIZE=1920x1080
while [ $# -gt 0 ]; do
  case "$1" in
    --atoms) ATOMS="$2"; shift 2 ;;
    --runs) RUNS="$2"; shift 2 ;;
    --threads) THREADS="$2"; shift 2 ;;
    --size) SIZE="$2"; shift 2 ;;
    *) echo "usage: bench/clear_skip_bench.sh [--atoms N] [--runs R] [--threads T] [--size WxH]" >&2; exit 1 ;;
  esac
done
source bench/common.sh
bench_setup clear_skip "case,atoms,variant,run,seconds,cpu_seconds,peak_rss_kb,same_image"
LOAD0=$(cut -d' ' -f1 /proc/loadavg)

cat > "$WORK/clear-map.toml" <<'EOF'
[volume]
color_by = "defect_scalar"
colormap_entries = [[0.0, 0.2, 0.3, 0.5, 0.0], [0.25, 0.2, 0.3, 0.5, 0.0], [0.35, 1.0, 0.6, 0.0, 0.05], [1.0, 1.0, 0.0, 0.0, 0.2]]
EOF
printf '[defects]\nbase_color = [0.25, 0.3, 0.4, 0.0]\n' > "$WORK/clear-base.toml"
printf '[volume]\ncolor_by = "auto"\n' > "$WORK/default.toml"

# one_case LABEL STORE SCENE: RUNS rounds of skip / no-skip, interleaved
one_case() {
  local label="$1" store="$2" scene="$3" t u s rss same
  for r in $(seq "$RUNS"); do
    for v in skip all; do
      local extra=()
      [ "$v" = all ] && extra=(--no-clear-skip)
      sync
      /usr/bin/time -f "%e %U %S %M" -o "$WORK/time.txt" $MVIS --threads "$THREADS" render "$store" \
        -o "$WORK/$label-$v.png" --scene "$scene" --size "$SIZE" --force "${extra[@]}" > "$WORK/out.txt" 2>/dev/null
      read -r t u s rss < "$WORK/time.txt"
      same=""
      if [ "$v" = all ]; then cmp -s "$WORK/$label-skip.png" "$WORK/$label-all.png" && same=yes || same=no; fi
      echo "$label,$ATOMS,$v,$r,$t,$(awk "BEGIN{print $u + $s}"),$rss,$same" >> "$CSV"
      echo "$label $v run $r: $t s wall, $u + $s s CPU: $(cat "$WORK/out.txt")"
    done
  done
}

$MVIS -q gen cu-line-defect --atoms "$ATOMS" -o "$WORK/line.dump" --force
$MVIS -q import "$WORK/line.dump" -o "$WORK/line.h5" --crystal "$WORK/line.dump.crystal.toml" --force
$MVIS -q --threads "$THREADS" prep "$WORK/line.h5"
$MVIS -q gen diamond-vacancy --atoms "$ATOMS" -o "$WORK/vac.dump" --force
$MVIS -q import "$WORK/vac.dump" -o "$WORK/vac.h5" --crystal "$WORK/vac.dump.crystal.toml" --force
$MVIS -q --threads "$THREADS" prep "$WORK/vac.h5"
one_case line-clear-map "$WORK/line.h5" "$WORK/clear-map.toml"
one_case vacancy-clear-base "$WORK/vac.h5" "$WORK/clear-base.toml"
one_case line-default "$WORK/line.h5" "$WORK/default.toml"
cp "$WORK/line-clear-map-skip.png" bench/results/clear-skip-line.png
cp "$WORK/vacancy-clear-base-skip.png" bench/results/clear-skip-vacancy.png

COMMIT=$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- . ':!bench' || echo "+dirty")
CMD="${MVIS_BIN:+MVIS_BIN=$MVIS_BIN }bench/clear_skip_bench.sh --atoms $ATOMS --runs $RUNS --threads $THREADS --size $SIZE"
/usr/bin/python3 - "$CSV" "$COMMIT" "$CMD" "$THREADS" "$LOAD0 at the start, $(cut -d' ' -f1 /proc/loadavg) at the end" <<'PY'
import csv, datetime, statistics, sys
path, commit, cmd, threads, load = sys.argv[1:]
rows = list(csv.DictReader(open(path)))
out = [f"\n### CPU render empty-space skip, {datetime.date.today()}, 2 cores, {threads} threads, commit {commit}\n\n",
       f"Command: `{cmd}` (medians of the runs, the two variants interleaved in the same run; load {load})\n\n",
       "| case | atoms | skip: CPU s (min–max) / wall s | every tet: CPU s (min–max) / wall s | CPU ratio every / skip | wall ratio | images identical |\n",
       "|---|---|---|---|---|---|---|\n"]
for name in dict.fromkeys(r["case"] for r in rows):
    a = [r for r in rows if r["case"] == name and r["variant"] == "skip"]
    b = [r for r in rows if r["case"] == name and r["variant"] == "all"]
    med = lambda rs, k: statistics.median(float(r[k]) for r in rs)
    rng = lambda rs, k: f"{min(float(r[k]) for r in rs):.2f}–{max(float(r[k]) for r in rs):.2f}"
    ca, cb, wa, wb = med(a, "cpu_seconds"), med(b, "cpu_seconds"), med(a, "seconds"), med(b, "seconds")
    same = "yes" if all(r["same_image"] == "yes" for r in b) else "NO"
    out.append(f"| {name} | {int(a[0]['atoms']):,} | {ca:.2f} ({rng(a, 'cpu_seconds')}) / {wa:.2f} | "
               f"{cb:.2f} ({rng(b, 'cpu_seconds')}) / {wb:.2f} | {cb / ca:.2f}× | {wb / wa:.2f}× | {same} |\n")
open("bench/RESULTS.md", "a").write("".join(out))
print("".join(out))
PY
