#!/usr/bin/env bash
# Tetrahedralization benchmark (issue: tetrahedralization). `mvis prep`
# (stages tetra + surface) against CGAL's own global Delaunay
# triangulation of the same points in the same run (bench/
# cgal_delaunay_peer: sequential, and Parallel_tag with a lock grid on the
# same thread count), on 1M random and 1M fcc atoms; the paper-size sponge;
# and a scaling series of random atoms under --mem 4G. Medians of RUNS runs
# with min-max, peak RSS. The peer's figure is its whole run (read + build)
# and, separately, its build alone.
#
# Usage: bench/prep_bench.sh [--quick] [--runs N] [--threads N]
#   --quick: 1 run, scaling to 4M only, no --alpha none runs.
# Appends a table to bench/RESULTS.md and writes bench/results/prep.csv.
set -euo pipefail
cd "$(dirname "$0")/.."

RUNS=3
THREADS=2
QUICK=0
SCALING="1000000 4000000 16000000"
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) QUICK=1; RUNS=1; SCALING="1000000 4000000"; shift ;;
    --runs) RUNS="$2"; shift 2 ;;
    --threads) THREADS="$2"; shift 2 ;;
    *) echo "usage: bench/prep_bench.sh [--quick] [--runs N] [--threads N]" >&2; exit 1 ;;
  esac
done

source bench/common.sh
bench_setup prep "case,atoms,run,seconds,peak_rss_kb,tets,build_s"
PEER=build/release/bench/cgal_delaunay_peer

# store NAME SAMPLE ATOMS: a fresh store $WORK/NAME.fresh.h5 (made once)
store() {
  local name="$1" sample="$2" atoms="$3"
  if [ ! -f "$WORK/$name.fresh.h5" ]; then
    local args=()
    [ "$atoms" != paper ] && args=(--atoms "$atoms")
    $MVIS -q gen "$sample" "${args[@]}" -o "$WORK/$name.gen.h5" --force
    $MVIS -q import "$WORK/$name.gen.h5" -o "$WORK/$name.fresh.h5" --force
    rm -f "$WORK/$name.gen.h5" "$WORK"/$name.gen.*.txt "$WORK"/$name.gen.*.toml
  fi
}
atoms_of() { info_field "$1" atoms; }
tets_of() { info_field "$1" mesh tets; }

# prep_case LABEL NAME RUNS ARGS...: mvis prep on a copy of the fresh store
prep_case() {
  local label="$1" name="$2" runs="$3"; shift 3
  local n; n=$(atoms_of "$WORK/$name.fresh.h5")
  for r in $(seq "$runs"); do
    cp "$WORK/$name.fresh.h5" "$WORK/$name.h5"
    rm -rf "$WORK/$name.h5.prep"
    sync
    /usr/bin/time -f "%e %M" -o "$WORK/time.txt" $MVIS -q --threads "$THREADS" "$@" prep "$WORK/$name.h5" "${PREP_ARGS[@]}"
    read -r t rss < "$WORK/time.txt"
    local tets; tets=$(tets_of "$WORK/$name.h5")
    echo "$label,$n,$r,$t,$rss,$tets," >> "$CSV"
    echo "$label run $r: $t s, peak RSS $((rss / 1024)) MiB, $tets tets"
  done
}
# peer_case LABEL NAME MODE: CGAL on every atom of the store at once
peer_case() {
  local label="$1" name="$2" mode="$3"
  local n; n=$(atoms_of "$WORK/$name.fresh.h5")
  for r in $(seq "$RUNS"); do
    sync
    /usr/bin/time -f "%e %M" -o "$WORK/time.txt" $PEER "$WORK/$name.fresh.h5" "$mode" "$THREADS" > "$WORK/peer.json"
    read -r t rss < "$WORK/time.txt"
    local cells build
    cells=$(/usr/bin/python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["cells"])' "$WORK/peer.json")
    build=$(/usr/bin/python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["build_s"])' "$WORK/peer.json")
    echo "$label,$n,$r,$t,$rss,$cells,$build" >> "$CSV"
    echo "$label run $r: $t s (build $build s), peak RSS $((rss / 1024)) MiB, $cells cells"
  done
}

for S in random fcc; do
  store "${S}1m" "$S" 1000000
  PREP_ARGS=(--alpha auto)
  prep_case "$S 1M: mvis prep --alpha auto" "${S}1m" "$RUNS"
  if [ "$QUICK" = 0 ]; then
    PREP_ARGS=(--alpha none)
    prep_case "$S 1M: mvis prep --alpha none" "${S}1m" 1
  fi
  peer_case "$S 1M: CGAL parallel global" "${S}1m" parallel
  peer_case "$S 1M: CGAL sequential global" "${S}1m" sequential
done
store sponge sponge paper
PREP_ARGS=(--alpha auto)
prep_case "sponge (paper size): mvis prep" sponge "$RUNS"
for N in $SCALING; do
  store "scale$N" random "$N"
  PREP_ARGS=(--alpha auto)
  prep_case "scaling random $N: mvis prep --mem 4G" "scale$N" 1 --mem 4G
done
rm -f "$WORK"/*.h5 "$WORK/peer.json"
rm -rf "$WORK"/*.prep

COMMIT=$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- . ':!bench' || echo "+dirty")
/usr/bin/python3 - "$CSV" "$COMMIT" "$(nproc)" "$RUNS" "$THREADS" <<'PY' | tee -a bench/RESULTS.md
import csv, datetime, statistics, sys
path, commit, cores, runs, threads = sys.argv[1:6]
rows = {}
for r in csv.DictReader(open(path)):
    rows.setdefault(r["case"], []).append(r)
def med(case, key="seconds"):
    return statistics.median(float(r[key]) for r in rows[case])
def span(case):
    v = [float(r["seconds"]) for r in rows[case]]
    return f"{min(v):.2f}-{max(v):.2f}"
print(f"\n### Prep (tetra + surface), {datetime.date.today()}, {cores} cores, {threads} threads, commit {commit}\n")
print("Command: `bench/prep_bench.sh` (medians of", runs, "runs where the run column says so; the peer is "
      "`bench/cgal_delaunay_peer` on the same store)\n")
print("| case | atoms | runs | median s | min-max s | peak RSS MiB | tets | µs/atom |")
print("|---|---|---|---|---|---|---|---|")
for case, v in rows.items():
    n = int(v[0]["atoms"])
    rss = max(int(r["peak_rss_kb"]) for r in v) / 1024
    extra = f" (build {med(case, 'build_s'):.2f})" if v[0]["build_s"] else ""
    print(f"| {case} | {n:,} | {len(v)} | {med(case):.2f}{extra} | {span(case)} | {rss:.0f} | {int(v[0]['tets']):,} | "
          f"{1e6 * med(case) / n:.2f} |")
print()
for s in ("random", "fcc"):
    mine = f"{s} 1M: mvis prep --alpha auto"
    for peer in ("CGAL parallel global", "CGAL sequential global"):
        p = f"{s} 1M: {peer}"
        if mine in rows and p in rows:
            r = med(p) / med(mine)
            verdict = "meets" if peer.startswith("CGAL parallel") and r >= 1.2 else (
                "**below target** (>= 1.2x)" if peer.startswith("CGAL parallel") else "")
            print(f"- {s} 1M: mvis prep is {r:.2f}x the speed of {peer} (whole runs) {verdict}")
    none = f"{s} 1M: mvis prep --alpha none"
    p = f"{s} 1M: CGAL parallel global"
    if none in rows and p in rows:
        print(f"- {s} 1M, same mesh as the peer (--alpha none): {med(p) / med(none):.2f}x CGAL parallel")
sp = "sponge (paper size): mvis prep"
if sp in rows:
    t = med(sp)
    print(f"- sponge: {t:.2f} s, target <= 6 s: {'meets' if t <= 6 else '**below target**'}")
scale = [(int(v[0]["atoms"]), med(c), max(int(r["peak_rss_kb"]) for r in v) / 2**20)
         for c, v in rows.items() if c.startswith("scaling")]
if len(scale) >= 2:
    scale.sort()
    growth = (scale[-1][1] / scale[-1][0]) / (scale[0][1] / scale[0][0])
    peak = max(s[2] for s in scale)
    print(f"- scaling {scale[0][0]:,} -> {scale[-1][0]:,} atoms: time per atom x{growth:.2f} (target <= 1.3: "
          f"{'meets' if growth <= 1.3 else '**below target**'}), peak RSS {peak:.2f} GiB (target <= 4.5: "
          f"{'meets' if peak <= 4.5 else '**above target**'})")
PY
