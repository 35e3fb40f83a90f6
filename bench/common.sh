# Sourced by the bench scripts (from the repository root): a release build,
# the work folder and CSV, and the timing and info helpers they share.

# bench_setup NAME HEADER [append]: builds the release preset, sets MVIS,
# WORK (bench/work/NAME) and CSV (bench/results/NAME.csv, started with
# HEADER). With "append" the rows of earlier runs stay: a CSV with the same
# header is appended to, and one with another header is first moved aside
# to bench/results/NAME-<its date>.csv (the script tells its runs apart by
# a column of its own, e.g. a run stamp). MVIS_BIN=PATH uses that binary
# instead (e.g. build/ci/tools/mvis, the same -O2 flags) and builds nothing.
bench_setup() {
  if [ -n "${MVIS_BIN:-}" ]; then
    MVIS="$MVIS_BIN"
  else
    cmake --preset release >/dev/null
    cmake --build --preset release -j "$(nproc)" >/dev/null
    MVIS=build/release/tools/mvis
  fi
  WORK="bench/work/$1"
  mkdir -p "$WORK" bench/results
  CSV="bench/results/$1.csv"
  if [ "${3:-}" = append ] && [ -f "$CSV" ]; then
    [ "$(head -1 "$CSV")" = "$2" ] && return 0
    mv "$CSV" "bench/results/$1-$(date -u -r "$CSV" +%Y%m%d-%H%M%S).csv"
  fi
  echo "$2" > "$CSV"
}

# timed_run COMMAND...: runs COMMAND once under /usr/bin/time, its stdout
# in $WORK/out.txt, and sets T (seconds), RSS (peak kB), CPU (user + system
# seconds of the command and its children, e.g. every rank of an mpirun on
# this node) and FRAME (the
# "in X s" of mvis render's report; empty for other commands). With
# STEP_LIMIT > 0 the command is stopped after that many seconds (SIGTERM:
# mvis removes its temporary files) and timed_run returns 1; any other
# failure ends the script.
timed_run() {
  local lim=() rc=0
  [ "${STEP_LIMIT:-0}" -gt 0 ] && lim=(timeout --signal=TERM "$STEP_LIMIT")
  sync
  /usr/bin/time -f "%e %M %U %S" -o "$WORK/time.txt" "${lim[@]}" "$@" > "$WORK/out.txt" || rc=$?
  local user sys
  read -r T RSS user sys < <(tail -1 "$WORK/time.txt")
  CPU=$(awk -v u="$user" -v s="$sys" 'BEGIN { printf "%.2f", u + s }')
  FRAME=$(sed -n 's/^rendered .* in \([0-9.]*\) s:.*/\1/p' "$WORK/out.txt")
  [ "$rc" = 0 ] && return 0
  [ "$rc" = 124 ] && [ ${#lim[@]} -gt 0 ] && return 1
  echo "$0: failed (exit $rc): $*" >&2
  exit 1
}

# measure LABEL ATOMS COMMAND...: runs COMMAND $RUNS times and appends
# "LABEL,ATOMS,run,seconds,peak_rss_kb" rows.
measure() {
  local label="$1" n="$2"; shift 2
  for r in $(seq "$RUNS"); do
    timed_run "$@"
    echo "$label,$n,$r,$T,$RSS" >> "$CSV"
    echo "$label run $r: $T s, peak RSS $((RSS / 1024)) MiB"
  done
}

# info_field FILE KEY [SUBKEY]: one field of `mvis info --json FILE`, e.g.
# "atoms" or "mesh tets".
info_field() {
  $MVIS info --json "$1" | /usr/bin/python3 -c 'import json, sys
v = json.load(sys.stdin)
for k in sys.argv[1:]: v = v[k]
print(v)' "${@:2}"
}

# lammps_cna_input DUMP OUT IN: writes the LAMMPS input IN that classifies
# the atoms of the fcc Cu text dump DUMP with compute cna/atom (what a
# scientist would run instead of the defects stage) and dumps id + CNA to
# OUT: an empty box of the dump's size, then rerun reads the atoms (cutoff
# between the first two fcc shells of Cu: 0.854 a).
lammps_cna_input() {
  local dump="$1" out="$2" in="$3" xl xh yl yh zl zh bounds
  read -r xl xh < <(sed -n 6p "$dump")
  read -r yl yh < <(sed -n 7p "$dump")
  read -r zl zh < <(sed -n 8p "$dump")
  bounds=$(sed -n 5p "$dump" | awk '{for (i = 4; i <= 6; ++i) printf "%s ", ($i == "pp" ? "p" : "s")}')
  cat > "$in" <<LMP
units metal
atom_style atomic
boundary $bounds
region box block $xl $xh $yl $yh $zl $zh
create_box 1 box
mass 1 63.546
pair_style zero 4.0
pair_coeff * *
compute cna all cna/atom 3.087
dump d all custom 1 $out id c_cna
dump_modify d first yes
rerun $dump dump x y z box yes purge yes add yes replace no format native
LMP
}

# vtk_scene STORE CHANNEL LO HI: the scene mvis and the VTK peer
# (bench/vtk_volume_peer.py) share: an iso camera fitted to the store at
# $W x $H, a viridis-like map of CHANNEL over [LO, HI], volume only.
# Writes $WORK/scene.json (VTK) and $WORK/scene.toml (mvis render --scene).
vtk_scene() {
  $MVIS info --json "$1" > "$WORK/info.json"
  /usr/bin/python3 - "$WORK/info.json" "$2" "$3" "$4" "$W" "$H" "$WORK/scene.json" "$WORK/scene.toml" <<'PY'
import json, math, sys
info = json.load(open(sys.argv[1]))
channel, lo, hi, w, h, js, tm = sys.argv[2], float(sys.argv[3]), float(sys.argv[4]), int(sys.argv[5]), int(sys.argv[6]), sys.argv[7], sys.argv[8]
blo, bhi = info["bounds"]
c = [(a + b) / 2 for a, b in zip(blo, bhi)]
r = 0.5 * math.dist(blo, bhi) * 1.05
fov = 30.0
half = min(math.radians(fov) / 2, math.atan(math.tan(math.radians(fov) / 2) * w / h))
d = r / math.sin(half)
eye = [c[k] + d / math.sqrt(3) for k in range(3)]
stops = [(0.267, 0.005, 0.329), (0.229, 0.322, 0.546), (0.128, 0.567, 0.551), (0.369, 0.789, 0.383), (0.993, 0.906, 0.144)]
entries = [[lo + (hi - lo) * i / 4, *stops[i], 0.004 + 0.05 * i / 4] for i in range(5)]
json.dump({"scalar": channel, "entries": entries, "eye": eye, "target": c, "up": [0, 0, 1], "fov": fov,
           "width": w, "height": h, "background": [1, 1, 1]}, open(js, "w"))
with open(tm, "w") as f:
    f.write(f'[image]\nwidth = {w}\nheight = {h}\nlegend = false\nbackground = [1, 1, 1]\n')
    f.write(f'[camera]\neye = {eye}\ntarget = {c}\nup = [0, 0, 1]\nfov = {fov}\n')
    f.write(f'[volume]\ncolor_by = "{channel}"\ncolormap_entries = {entries}\n[surface]\nshow = false\n')
PY
}

# image_rmse A.png B.png: RMSE of RGB in [0, 1]
image_rmse() {
  /usr/bin/python3 - "$1" "$2" <<'PY'
import sys
import numpy as np
import vtk
from vtk.util.numpy_support import vtk_to_numpy
def load(p):
    r = vtk.vtkPNGReader(); r.SetFileName(p); r.Update()
    img = r.GetOutput(); w, h, _ = img.GetDimensions()
    a = vtk_to_numpy(img.GetPointData().GetScalars()).reshape(h, w, -1)[:, :, :3].astype(float) / 255
    return a[::-1]  # VTK images start at the bottom row
a, b = load(sys.argv[1]), load(sys.argv[2])
print(f"{np.sqrt(np.mean((a - b) ** 2)):.4f}")
PY
}

# make_apt_tip POS N RRNG [MASSES]: a synthetic atom-probe tip, N ions
# uniform in a cylinder (radius 40 nm, 200 nm long) as a big-endian .pos,
# masses drawn from the comma list MASSES (+ N(0, 0.05) Da noise), and the
# .rrng that ranges Al, Fe and Cu (seed 1: the same file every run)
make_apt_tip() {
  /usr/bin/python3 - "$1" "$2" "$3" "${4:-13.5,27.0,28.0,29.0,56.0,63.0,70.0}" <<'PY'
import sys, numpy as np
path, n, rr, masses = sys.argv[1], int(sys.argv[2]), sys.argv[3], [float(m) for m in sys.argv[4].split(",")]
rng = np.random.default_rng(1)
a = np.empty((n, 4), dtype=">f4")
r = 40 * np.sqrt(rng.random(n)); t = 2 * np.pi * rng.random(n)
a[:, 0] = r * np.cos(t); a[:, 1] = r * np.sin(t); a[:, 2] = 200 * rng.random(n)
a[:, 3] = rng.choice(masses, n) + rng.normal(0, 0.05, n)
a.tofile(path)
open(rr, "w").write("[Ions]\nNumber=3\nIon1=Al\nIon2=Fe\nIon3=Cu\n[Ranges]\nNumber=5\n"
  "Range1=13.3 13.7 Vol:0.01 Al:1 Color:CCCCCC\nRange2=26.8 27.2 Vol:0.01 Al:1 Color:CCCCCC\n"
  "Range3=27.8 28.2 Vol:0.01 Fe:1 Color:FF0000\nRange4=55.8 56.2 Vol:0.01 Fe:1 Color:FF0000\n"
  "Range5=62.8 63.2 Vol:0.01 Cu:1 Color:C88033\n")
PY
}
