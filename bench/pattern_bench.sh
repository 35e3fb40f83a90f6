#!/usr/bin/env bash
# Pattern tetrahedralization benchmark (issue 19). On a free 1M-atom fcc
# crystal: `mvis prep --tetra pattern` (tetra + surface) against CGAL's own
# Parallel_tag global Delaunay of the same points (bench/cgal_delaunay_peer,
# same thread count) and against `mvis prep --tetra delaunay`, all in the
# same run; then the stored mesh bytes per atom, pattern against Delaunay,
# on the same crystal with 0.2 % of its atoms removed (vacancies): the
# /tetra group (tets and pattern storage) and the whole mesh stage file.
# Medians of RUNS runs with min-max.
#
# Usage: bench/pattern_bench.sh [--runs N] [--threads N] [--atoms N] [--build DIR]
#   --build DIR: use the binaries of an existing Release build (e.g.
#   build/ci, -O2 like the release preset) instead of building build/release.
# Appends a table to bench/RESULTS.md and writes bench/results/pattern.csv.
set -euo pipefail
cd "$(dirname "$0")/.."

RUNS=3
THREADS=2
ATOMS=1000000
while [ $# -gt 0 ]; do
  case "$1" in
    --runs) RUNS="$2"; shift 2 ;;
    --threads) THREADS="$2"; shift 2 ;;
    --atoms) ATOMS="$2"; shift 2 ;;
    --build) BUILD="$2"; shift 2 ;;
    *) echo "usage: bench/pattern_bench.sh [--runs N] [--threads N] [--atoms N] [--build DIR]" >&2; exit 1 ;;
  esac
done

source bench/common.sh
if [ -n "${BUILD:-}" ]; then
  # bench_setup without its build
  MVIS="$BUILD/tools/mvis" WORK=bench/work/pattern CSV=bench/results/pattern.csv
  mkdir -p "$WORK" bench/results
  echo "case,atoms,run,seconds,peak_rss_kb,tets,extra,cpu" > "$CSV"
else
  bench_setup pattern "case,atoms,run,seconds,peak_rss_kb,tets,extra,cpu"
fi
PEER="${BUILD:-build/release}/bench/cgal_delaunay_peer"

# crystal NAME EVERY: a free fcc store $WORK/NAME.fresh.h5 with its crystal
# spec; EVERY > 0 drops every EVERY-th atom (vacancies)
crystal() {
  local name="$1" every="$2"
  [ -f "$WORK/$name.fresh.h5" ] && return
  $MVIS -q gen fcc --atoms "$ATOMS" -o "$WORK/$name.dump" --force
  # free faces: the generator writes a periodic box
  sed -i '/ITEM: BOX BOUNDS/s/pp/ff/g' "$WORK/$name.dump"
  if [ "$every" -gt 0 ]; then
    awk -v every="$every" 'BEGIN { n = 0; body = 0 }
      /^ITEM: ATOMS/ { body = 1; print; next }
      body == 0 { print; next }
      { if (++n % every != 0) print }' "$WORK/$name.dump" > "$WORK/$name.tmp"
    local kept; kept=$(awk '/^ITEM: ATOMS/ { body = 1; next } body { n++ } END { print n }' "$WORK/$name.tmp")
    awk -v kept="$kept" 'prev == "ITEM: NUMBER OF ATOMS" { print kept; prev = ""; next } { print; prev = $0 }' \
      "$WORK/$name.tmp" > "$WORK/$name.dump"
    rm -f "$WORK/$name.tmp"
  fi
  $MVIS -q import "$WORK/$name.dump" -o "$WORK/$name.fresh.h5" --crystal "$WORK/$name.dump.crystal.toml" --force
  rm -f "$WORK/$name.dump"
}
# prep_case LABEL NAME RUNS ARGS...: mvis prep on a copy of the fresh store
# (the copy is kept as $WORK/NAME.h5 for the byte count)
prep_case() {
  local label="$1" name="$2" runs="$3"; shift 3
  local n; n=$(info_field "$WORK/$name.fresh.h5" atoms)
  for r in $(seq "$runs"); do
    rm -rf "$WORK/$name.h5" "$WORK/$name.h5.d" "$WORK/$name.h5.prep"
    cp "$WORK/$name.fresh.h5" "$WORK/$name.h5"
    timed_run $MVIS -q --threads "$THREADS" prep "$WORK/$name.h5" --no-defects "$@"
    local tets; tets=$(info_field "$WORK/$name.h5" mesh tets)
    echo "$label,$n,$r,$T,$RSS,$tets,,$CPU" >> "$CSV"
    echo "$label run $r: $T s ($CPU s CPU), peak RSS $((RSS / 1024)) MiB, $tets tets"
  done
}
# bytes_case LABEL NAME: the stored mesh of $WORK/NAME.h5 (h5py): bytes of
# the /tetra group's datasets, and of the whole stage file
bytes_case() {
  local label="$1" name="$2"
  local n; n=$(info_field "$WORK/$name.h5" atoms)
  local tetra; tetra=$(/usr/bin/python3 - "$WORK/$name.h5.d/mesh.h5" <<'PY'
import h5py, sys
total = 0
def visit(name, obj):
    global total
    if isinstance(obj, h5py.Dataset):
        total += obj.id.get_storage_size()
with h5py.File(sys.argv[1], "r") as f:
    f["tetra"].visititems(visit)
print(total)
PY
)
  local file; file=$(stat -c %s "$WORK/$name.h5.d/mesh.h5")
  local tets; tets=$(info_field "$WORK/$name.h5" mesh tets)
  echo "$label,$n,1,0,0,$tets,$tetra:$file,0" >> "$CSV"
  echo "$label: /tetra $tetra bytes, mesh.h5 $file bytes for $n atoms"
}

crystal fcc 0
prep_case "fcc: mvis prep --tetra pattern" fcc "$RUNS" --tetra pattern
prep_case "fcc: mvis prep --tetra delaunay" fcc "$RUNS" --tetra delaunay
N=$(info_field "$WORK/fcc.fresh.h5" atoms)
for r in $(seq "$RUNS"); do
  timed_run $PEER "$WORK/fcc.fresh.h5" parallel "$THREADS"
  cells=$(/usr/bin/python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["cells"])' "$WORK/out.txt")
  build=$(/usr/bin/python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["build_s"])' "$WORK/out.txt")
  echo "fcc: CGAL parallel global,$N,$r,$T,$RSS,$cells,$build,$CPU" >> "$CSV"
  echo "fcc: CGAL parallel global run $r: $T s ($CPU s CPU, build $build s), $cells cells"
done
crystal vac 500
prep_case "fcc 0.2% vacancies: mvis prep --tetra pattern" vac "$RUNS" --tetra pattern
bytes_case "fcc 0.2% vacancies: stored mesh (pattern)" vac
prep_case "fcc 0.2% vacancies: mvis prep --tetra delaunay" vac 1 --tetra delaunay
bytes_case "fcc 0.2% vacancies: stored mesh (delaunay)" vac
rm -rf "$WORK"/*.h5 "$WORK"/*.h5.d "$WORK"/*.prep

COMMIT=$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- . ':!bench' || echo "+dirty")
/usr/bin/python3 - "$CSV" "$COMMIT" "$(nproc)" "$RUNS" "$THREADS" <<'PY' | tee -a bench/RESULTS.md
import csv, datetime, statistics, sys
path, commit, cores, runs, threads = sys.argv[1:6]
rows = {}
for r in csv.DictReader(open(path)):
    rows.setdefault(r["case"], []).append(r)
def med(case, key="seconds"):
    return statistics.median(float(r[key]) for r in rows[case])
print(f"\n### Pattern tetrahedralization, {datetime.date.today()}, {cores} cores, {threads} threads, commit {commit}\n")
print(f"Command: `bench/pattern_bench.sh` (medians of {runs} runs; the peer is `bench/cgal_delaunay_peer STORE "
      f"parallel {threads}` on the same store, its whole run)\n")
print("| case | atoms | runs | median s | min-max s | median CPU s | peak RSS MiB | tets | notes |")
print("|---|---|---|---|---|---|---|---|---|")
for case, v in rows.items():
    n = int(v[0]["atoms"])
    s = [float(r["seconds"]) for r in v]
    rss = max(int(r["peak_rss_kb"]) for r in v) / 1024
    note = v[0]["extra"]
    if ":" in note:
        tetra, whole = (int(x) for x in note.split(":"))
        note = f"/tetra {tetra / n:.2f} B/atom, mesh.h5 {whole / n:.2f} B/atom"
    elif note:
        note = f"build {statistics.median(float(r['extra']) for r in v):.2f} s"
    cpu = statistics.median(float(r["cpu"]) for r in v)
    print(f"| {case} | {n:,} | {len(v)} | {statistics.median(s):.2f} | {min(s):.2f}-{max(s):.2f} | {cpu:.2f} | {rss:.0f} | "
          f"{int(v[0]['tets']):,} | {note} |")
print()
pat, dl, peer = "fcc: mvis prep --tetra pattern", "fcc: mvis prep --tetra delaunay", "fcc: CGAL parallel global"
if pat in rows and peer in rows:
    r = med(peer) / med(pat)
    print(f"- fcc: pattern tetra+surface is {r:.2f}x the speed of CGAL Parallel_tag global Delaunay (target >= 5: "
          f"{'meets' if r >= 5 else '**below target**'}); --tetra delaunay {med(peer) / med(dl):.2f}x; in CPU "
          f"seconds (user + system) {med(peer, 'cpu') / med(pat, 'cpu'):.2f}x")
    vp = "fcc 0.2% vacancies: mvis prep --tetra pattern"
    if vp in rows:
        print(f"- fcc with 0.2 % vacancies: pattern {med(vp):.2f} s ({med(vp, 'cpu'):.2f} s CPU), "
              f"{med(peer) / med(vp):.2f}x the peer's time on the perfect crystal")
bp, bd = "fcc 0.2% vacancies: stored mesh (pattern)", "fcc 0.2% vacancies: stored mesh (delaunay)"
if bp in rows and bd in rows:
    tp, wp = (int(x) for x in rows[bp][0]["extra"].split(":"))
    td, wd = (int(x) for x in rows[bd][0]["extra"].split(":"))
    print(f"- 0.2 % vacancies: stored tets (/tetra) pattern / delaunay = {100 * tp / td:.1f} % (target <= 10 %: "
          f"{'meets' if tp <= 0.1 * td else '**above target**'}); whole mesh file {100 * wp / wd:.1f} %")
PY
