#!/usr/bin/env bash
# CPU renderer benchmark (issue: CPU renderer). volume-surface at
# 1920x1080 on a mesh of about 1M tets (cu-line-defect, 190k atoms,
# coloured by the combined defect scalar) and on the 1M-atom sponge
# (~6M tets, coloured by species) and 1M random atoms (convex hull,
# 6.7M tets, volume only), against VTK's
# vtkUnstructuredGridVolumeRayCastMapper (python3-vtk9 under xvfb-run) on
# the same mesh (mvis export --to vtu), scalar, colour and opacity map and
# camera, in the same run, with the image difference (RMSE of RGB in
# [0, 1]). The comparison renders the volume only (--no-surface: VTK's
# mapper has no surface pass). Then peak RSS: a 16M-atom store at
# 3840x2160 (--full), and a 16384x16384 image written tile by tile.
# Medians of RUNS runs, min-max.
#
# --memory: only peak RSS against --mem (issue 21 item 5): the same store
# (ATOMS_MEM random atoms, --alpha none) in XRAY at 4096x4096 and
# 16384x16384 and volume-surface at 2048x2048 and 8192x8192 (zoom 1/4:
# as many covered pixels as a whole 2048x2048 image), each pair's RSS ratio
# (target: flat), then volume-surface of 4M random atoms at 640x480 and
# 1920x1080 under --mem 2G (and, with --full, 16M at 3840x2160), each
# against the 2 GiB of --mem.
#
# Usage: bench/render_bench.sh [--quick|--full] [--memory] [--runs N] [--threads N]
# Appends a table to bench/RESULTS.md and writes bench/results/render.csv
# (--memory: bench/results/render-memory.csv).
set -euo pipefail
cd "$(dirname "$0")/.."

RUNS=3
THREADS=2
MODE=default
MEMORY=0
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) MODE=quick; RUNS=1; shift ;;
    --full) MODE=full; shift ;;
    --memory) MEMORY=1; shift ;;
    --runs) RUNS="$2"; shift 2 ;;
    --threads) THREADS="$2"; shift 2 ;;
    *) echo "usage: bench/render_bench.sh [--quick|--full] [--memory] [--runs N] [--threads N]" >&2; exit 1 ;;
  esac
done

source bench/common.sh
if [ "$MEMORY" = 1 ]; then
  bench_setup render-memory "case,atoms,tets,seconds,cpu_s,peak_rss_kb,mem"
  # mem_case LABEL STORE MEM ARGS...: one render, whole command
  mem_case() {
    local label="$1" store="$2" mem="$3"; shift 3
    timed_run $MVIS -q --threads "$THREADS" --mem "$mem" render "$store" -o "$WORK/m.png" --force "$@"
    echo "$label,$(info_field "$store" atoms),$(info_field "$store" mesh tets),$T,$CPU,$RSS,$mem" >> "$CSV"
    echo "$label: $T s (CPU $CPU s), peak RSS $((RSS / 1024)) MiB under --mem $mem, load $(cut -d' ' -f1 /proc/loadavg)"
    rm -f "$WORK/m.png" "$WORK/m.scene.toml"
  }
  ATOMS_MEM=100000; [ "$MODE" = quick ] && ATOMS_MEM=20000
  $MVIS -q gen random --atoms $ATOMS_MEM -o "$WORK/r.h5" --force
  $MVIS -q import "$WORK/r.h5" -o "$WORK/small.h5" --force
  $MVIS -q --threads "$THREADS" prep "$WORK/small.h5" --alpha none --no-defects
  B=16384; V=8192; [ "$MODE" = quick ] && { B=8192; V=4096; }
  mem_case "xray 4096x4096" "$WORK/small.h5" 2G --mode xray --size 4096x4096
  mem_case "xray ${B}x${B}" "$WORK/small.h5" 2G --mode xray --size ${B}x${B}
  mem_case "volume-surface 2048x2048 zoom 1/4" "$WORK/small.h5" 2G --size 2048x2048 --zoom 0.25
  mem_case "volume-surface ${V}x${V} zoom 1/4" "$WORK/small.h5" 2G --size ${V}x${V} --zoom 0.25
  for N in 4000000 $([ "$MODE" = full ] && echo 16000000); do
    [ "$MODE" = quick ] && break
    $MVIS -q gen random --atoms $N -o "$WORK/r.h5" --force
    $MVIS -q import "$WORK/r.h5" -o "$WORK/big.h5" --force
    rm -f "$WORK/r.h5"
    $MVIS -q --threads "$THREADS" prep "$WORK/big.h5" --no-defects --mem 4G
    if [ "$N" = 4000000 ]; then
      mem_case "volume-surface ${N} atoms 640x480" "$WORK/big.h5" 2G --size 640x480
      mem_case "volume-surface ${N} atoms 1920x1080" "$WORK/big.h5" 2G --size 1920x1080
    else
      mem_case "volume-surface ${N} atoms 3840x2160" "$WORK/big.h5" 2G --size 3840x2160
    fi
    rm -rf "$WORK/big.h5" "$WORK/big.h5.d" "$WORK/big.h5.prep"
  done
  rm -rf "$WORK"/*.h5 "$WORK"/*.h5.d "$WORK"/*.h5.prep
  COMMIT=$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- . ':!bench' || echo "+dirty")
  /usr/bin/python3 - "$CSV" "$COMMIT" "$(nproc)" "$THREADS" "$(cut -d' ' -f1-3 /proc/loadavg)" <<'PY' | tee -a bench/RESULTS.md
import csv, datetime, sys
path, commit, cores, threads, load = sys.argv[1:6]
rows = list(csv.DictReader(open(path)))
print(f"\n### CPU renderer memory under --mem, {datetime.date.today()}, {cores} cores, {threads} threads, commit {commit}\n")
print(f"Command: `bench/render_bench.sh --memory` (one run each, whole command; load at the end {load})\n")
print("| case | atoms | tets | seconds | CPU s | peak RSS | --mem | |")
print("|---|---|---|---|---|---|---|---|")
gib = {"2G": 2.0}
prev = None
for r in rows:
    rss = int(r["peak_rss_kb"]) / 1024
    note = ""
    if prev and r["case"].split()[0] == prev["case"].split()[0] and r["atoms"] == prev["atoms"] and "atoms" not in r["case"]:
        ratio = int(r["peak_rss_kb"]) / int(prev["peak_rss_kb"])
        note = f"{ratio:.2f}x the smaller image's RSS (target: flat)"
    elif "atoms" in r["case"]:
        lim = gib.get(r["mem"], 0) * 1024
        note = f"within --mem: {'met' if rss <= lim else 'not met'}" if lim else ""
    print(f"| {r['case']} | {r['atoms']} | {r['tets']} | {float(r['seconds']):.1f} | {float(r['cpu_s']):.1f} | {rss:.0f} MiB | {r['mem']} | {note} |")
    prev = r
PY
  exit 0
fi
command -v xvfb-run >/dev/null || { echo "xvfb-run not found: run tools/setup-deps.sh" >&2; exit 1; }
bench_setup render "case,tets,run,seconds,peak_rss_kb,rmse"

W=1920; H=1080
[ "$MODE" = quick ] && { W=960; H=540; }

# render_case LABEL STORE CHANNEL LO HI
render_case() {
  local label="$1" store="$2"
  vtk_scene "$store" "$3" "$4" "$5"
  local tets; tets=$(info_field "$store" mesh tets)
  for r in $(seq "$RUNS"); do
    sync
    /usr/bin/time -f "%e %M" -o "$WORK/time.txt" $MVIS -q --threads "$THREADS" render "$store" -o "$WORK/mvis.png" \
      --scene "$WORK/scene.toml" --force
    read -r t rss < "$WORK/time.txt"
    echo "$label: mvis render,$tets,$r,$t,$rss," >> "$CSV"
    echo "$label mvis run $r: $t s, peak RSS $((rss / 1024)) MiB"
  done
  $MVIS -q export "$store" --to vtu -o "$WORK/mesh.vtu" --force
  /usr/bin/time -f "%e %M" -o "$WORK/time.txt" xvfb-run -a -s "-screen 0 ${W}x${H}x24" \
    /usr/bin/python3 bench/vtk_volume_peer.py "$WORK/mesh.vtu" "$WORK/scene.json" "$WORK/vtk.png" "$RUNS" > "$WORK/vtk.json"
  read -r t rss < "$WORK/time.txt"
  local diff; diff=$(image_rmse "$WORK/mvis.png" "$WORK/vtk.png")
  /usr/bin/python3 - "$WORK/vtk.json" "$label" "$tets" "$rss" "$diff" >> "$CSV" <<'PY'
import json, sys
j = json.load(open(sys.argv[1]))
label, tets, rss, diff = sys.argv[2:6]
print(f"{label}: VTK first frame (setup + render),{tets},1,{j['setup_s']:.3f},{rss},{diff}")
for i, f in enumerate(j["frames"]):
    print(f"{label}: VTK frame,{tets},{i + 1},{f:.3f},{rss},{diff}")
PY
  echo "$label VTK: $(cat "$WORK/vtk.json" | cut -c1-120); image RMSE $diff"
  cp "$WORK/mvis.png" "bench/results/render-$label-mvis.png"
  cp "$WORK/vtk.png" "bench/results/render-$label-vtk.png"
  rm -f "$WORK/mesh.vtu"
}

ATOMS_DEF=190000; ATOMS_SPONGE=1000000
[ "$MODE" = quick ] && { ATOMS_DEF=40000; ATOMS_SPONGE=100000; }
$MVIS -q gen cu-line-defect --atoms $ATOMS_DEF -o "$WORK/def.dump" --force
$MVIS -q import "$WORK/def.dump" -o "$WORK/def.h5" --crystal "$WORK/def.dump.crystal.toml" --force
$MVIS -q --threads "$THREADS" prep "$WORK/def.h5"
render_case "defects" "$WORK/def.h5" defect_scalar 0 0.6
$MVIS -q gen sponge --atoms $ATOMS_SPONGE -o "$WORK/sponge.h5" --force
$MVIS -q import "$WORK/sponge.h5" -o "$WORK/sp.h5" --force
$MVIS -q --threads "$THREADS" prep "$WORK/sp.h5"
render_case "sponge" "$WORK/sp.h5" species 0 1
# 1M random atoms, the convex hull (--alpha none: the mesh VTK gets), and
# a turntable of ORBIT frames through one render session (frames/s)
ATOMS_RANDOM=1000000; ORBIT=36
[ "$MODE" = quick ] && { ATOMS_RANDOM=100000; ORBIT=6; }
$MVIS -q gen random --atoms $ATOMS_RANDOM -o "$WORK/random.h5" --force
$MVIS -q import "$WORK/random.h5" -o "$WORK/rnd.h5" --force
$MVIS -q --threads "$THREADS" prep "$WORK/rnd.h5" --alpha none
render_case "random" "$WORK/rnd.h5" species 0 1
vtk_scene "$WORK/rnd.h5" species 0 1
/usr/bin/time -f "%e %M" -o "$WORK/time.txt" $MVIS --threads "$THREADS" render "$WORK/rnd.h5" -o "$WORK/orbit.png" \
  --scene "$WORK/scene.toml" --orbit $ORBIT --force > "$WORK/orbit.txt"
read -r t rss < "$WORK/time.txt"
fps=$(sed -n 's/^.* frames in .* s: \([0-9.]*\) frames\/s.*/\1/p' "$WORK/orbit.txt")
echo "orbit $ORBIT frames (random),$(info_field "$WORK/rnd.h5" mesh tets),1,$t,$rss,fps $fps" >> "$CSV"
echo "orbit $ORBIT frames: $t s, $fps frames/s"
rm -f "$WORK"/orbit-*

# GL modes (OSMesa llvmpipe, 2 threads): the volume mode against the CPU
# volume render of the same mesh and scene, the surface of the default
# sponge, atom-ball of 1M (and, --full, 16M) random atoms
gl_case() {  # LABEL STORE TETS ARGS...
  local label="$1" store="$2" tets="$3"; shift 3
  for r in $(seq "$RUNS"); do
    sync
    /usr/bin/time -f "%e %M" -o "$WORK/time.txt" $MVIS -q --threads "$THREADS" render "$store" -o "$WORK/gl.png" "$@" --force
    read -r t rss < "$WORK/time.txt"
    echo "$label,$tets,$r,$t,$rss,$DIFF" >> "$CSV"
    echo "$label run $r: $t s, peak RSS $((rss / 1024)) MiB"
  done
}
vtk_scene "$WORK/def.h5" defect_scalar 0 0.6
sed -i 's/^\[image\]/[image]\nmode = "volume"/' "$WORK/scene.toml"
tets=$(info_field "$WORK/def.h5" mesh tets)
DIFF=""
gl_case "GL volume (defects mesh)" "$WORK/def.h5" "$tets" --scene "$WORK/scene.toml"
cp "$WORK/gl.png" "$WORK/glvol.png"
$MVIS -q --threads "$THREADS" render "$WORK/def.h5" -o "$WORK/cpuvol.png" --scene "$WORK/scene.toml" --mode volume-surface --force
DIFF=$(image_rmse "$WORK/glvol.png" "$WORK/cpuvol.png")
sed -i "s/^GL volume (defects mesh),\(.*\),$/GL volume (defects mesh),\1,$DIFF/" "$CSV"
echo "GL volume vs CPU volume image RMSE $DIFF"
DIFF=""
$MVIS -q gen sponge -o "$WORK/sponge-default.h5" --force
$MVIS -q import "$WORK/sponge-default.h5" -o "$WORK/spd.h5" --force
$MVIS -q --threads "$THREADS" prep "$WORK/spd.h5"
tris=$(info_field "$WORK/spd.h5" mesh surface_triangles)
gl_case "GL surface (default sponge)" "$WORK/spd.h5" "$tris" --mode surface --size ${W}x${H}
for N in 1000000 $([ "$MODE" = full ] && echo 16000000); do
  $MVIS -q gen random --atoms $N -o "$WORK/atoms.h5" --force
  $MVIS -q import "$WORK/atoms.h5" -o "$WORK/at.h5" --force
  gl_case "GL atoms ($N atoms)" "$WORK/at.h5" "$N" --mode atoms --size ${W}x${H}
  rm -f "$WORK/atoms.h5" "$WORK/at.h5"
done

# peak RSS of a 16384x16384 image written tile by tile (XRAY of the defect
# mesh: the image is what grows; 256 rows at a time)
BIG=16384; [ "$MODE" = quick ] && BIG=4096
tets=$(info_field "$WORK/def.h5" mesh tets)
/usr/bin/time -f "%e %M" -o "$WORK/time.txt" $MVIS -q --threads "$THREADS" render "$WORK/def.h5" -o "$WORK/big.png" \
  --mode xray --size ${BIG}x${BIG} --tile 256 --force
read -r t rss < "$WORK/time.txt"
echo "xray ${BIG}x${BIG} tiled (256 rows),$tets,1,$t,$rss," >> "$CSV"
echo "xray ${BIG}x${BIG}: $t s, peak RSS $((rss / 1024)) MiB"
rm -f "$WORK/big.png"

if [ "$MODE" = full ]; then
  $MVIS -q gen random --atoms 16000000 -o "$WORK/r16.h5" --force
  $MVIS -q import "$WORK/r16.h5" -o "$WORK/s16.h5" --force
  rm -f "$WORK/r16.h5"
  $MVIS -q --threads "$THREADS" prep "$WORK/s16.h5" --mem 4G
  tets=$(info_field "$WORK/s16.h5" mesh tets)
  /usr/bin/time -f "%e %M" -o "$WORK/time.txt" $MVIS -q --threads "$THREADS" render "$WORK/s16.h5" -o "$WORK/r16.png" \
    --mode volume-surface --color-by species --size 3840x2160 --force
  read -r t rss < "$WORK/time.txt"
  echo "volume-surface 16M atoms 3840x2160,$tets,1,$t,$rss," >> "$CSV"
  echo "16M atoms at 3840x2160: $t s, peak RSS $((rss / 1024)) MiB"
  rm -f "$WORK/s16.h5" "$WORK/r16.png"
fi
rm -f "$WORK"/*.dump "$WORK"/*.h5 "$WORK"/*.png "$WORK"/*.txt "$WORK"/*.toml
rm -rf "$WORK"/*.prep

COMMIT=$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- . ':!bench' || echo "+dirty")
/usr/bin/python3 - "$CSV" "$COMMIT" "$(nproc)" "$RUNS" "$THREADS" "$W" "$H" <<'PY' | tee -a bench/RESULTS.md
import csv, datetime, statistics, sys
path, commit, cores, runs, threads, w, h = sys.argv[1:8]
rows = {}
for r in csv.DictReader(open(path)):
    rows.setdefault(r["case"], []).append(r)
def med(c): return statistics.median(float(r["seconds"]) for r in rows[c])
def rng(c):
    v = [float(r["seconds"]) for r in rows[c]]
    return f"{min(v):.2f}-{max(v):.2f}"
print(f"\n### CPU renderer, {datetime.date.today()}, {cores} cores, {threads} threads, commit {commit}\n")
print(f"Command: `bench/render_bench.sh` (volume only, {w}x{h}, medians of {runs} runs; VTK: vtkUnstructuredGridVolumeRayCastMapper, frames after the first)\n")
print("| case | tets | mvis s/frame (min-max) | VTK s/frame | VTK first frame | mvis speed-up vs VTK frames | target | image RMSE | mvis peak RSS |")
print("|---|---|---|---|---|---|---|---|---|")
for label in ("defects", "sponge", "random"):
    m, v, v1 = f"{label}: mvis render", f"{label}: VTK frame", f"{label}: VTK first frame (setup + render)"
    if m not in rows or v not in rows: continue
    ratio = med(v) / med(m)
    rss = max(int(r["peak_rss_kb"]) for r in rows[m]) / 1024
    tgt = 5 if label == "random" else 10  # issue 21: 1M random >= 5x VTK's warm frame
    print(f"| {label} | {rows[m][0]['tets']} | {med(m):.2f} ({rng(m)}) | {med(v):.2f} | {med(v1):.2f} | {ratio:.2f}x | >= {tgt}x: "
          f"{'met' if ratio >= tgt else 'not met'} | {rows[v][0]['rmse']} | {rss:.0f} MiB |")
print("\n| GL case | tets / triangles / atoms | s/frame (min-max) | target | CPU volume s/frame, ratio CPU/GL | image RMSE vs CPU volume | peak RSS |")
print("|---|---|---|---|---|---|---|")
targets = {"GL surface": ("<= 0.5 s", 0.5), "GL atoms (1000000": ("<= 1 s", 1.0)}
for c in rows:
    if not c.startswith("GL"): continue
    t = med(c)
    tgt = next(((txt, lim) for k, (txt, lim) in targets.items() if c.startswith(k)), None)
    verdict = f"{tgt[0]}: {'met' if t <= tgt[1] else 'not met'}" if tgt else "-"
    rss = max(int(r["peak_rss_kb"]) for r in rows[c]) / 1024
    cpu = "-"
    if c.startswith("GL volume") and "defects: mvis render" in rows:  # the same mesh, scene and size
        cpu = f"{med('defects: mvis render'):.2f}, {med('defects: mvis render') / t:.2f}x"
    print(f"| {c} | {rows[c][0]['tets']} | {t:.2f} ({rng(c)}) | {verdict} | {cpu} | {rows[c][0]['rmse'] or '-'} | {rss:.0f} MiB |")
for c, rs in rows.items():
    if c.startswith("orbit"):
        print(f"\n{c}: {float(rs[0]['seconds']):.1f} s in all, {rs[0]['rmse']} (one render session)")
print("\n| memory case | tets | seconds | peak RSS | target |")
print("|---|---|---|---|---|")
for c, rs in rows.items():
    if "tiled" in c or "16M" in c:
        rss = int(rs[0]["peak_rss_kb"]) / 1024 ** 2
        lim = 1.5 if "tiled" in c else 2.0
        print(f"| {c} | {rs[0]['tets']} | {float(rs[0]['seconds']):.1f} | {rss:.2f} GiB | <= {lim} GiB: {'met' if rss <= lim else 'not met'} |")
PY
