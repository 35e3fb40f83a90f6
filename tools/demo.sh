#!/usr/bin/env bash
# Set-up + build + the main job on built-in samples: generate the paper's
# ten datasets with their ground truth, import one (the CaCuO2 spiral) into
# a brick store, tetrahedralize it with its surface, summarise. Results go
# to out/ (the demo's own folder: its files are replaced on every run).
#
# Usage: tools/demo.sh [--atoms N]   (N: atoms of the main sample)
set -euo pipefail
cd "$(dirname "$0")/.."

ATOMS=199764
while [ $# -gt 0 ]; do
  case "$1" in
    --atoms) ATOMS="$2"; shift 2 ;;
    *) echo "usage: tools/demo.sh [--atoms N]" >&2; exit 1 ;;
  esac
done

tools/setup-deps.sh
cmake --preset release >/dev/null
cmake --build --preset release -j "$(nproc)"
MVIS=build/release/tools/mvis

mkdir -p out/samples
echo "== generate the paper's ten samples (H5MD + crystal spec + ground truth)"
: > out/samples.txt
for S in nacl-cracked cu-line-defect diamond-vacancy diamond-a-centers graphite-slided pd-hydrogen \
         cacuo2-spiral sponge qdot qdot-alloy; do
  ARGS=()
  [ "$S" = cacuo2-spiral ] && ARGS=(--atoms "$ATOMS")
  $MVIS gen "$S" -o "out/samples/$S.h5" "${ARGS[@]}" --force | tee -a out/samples.txt
done
echo "== import the CaCuO2 spiral into the brick store, with its crystal spec"
$MVIS import out/samples/cacuo2-spiral.h5 -o out/sample.h5 --brick-atoms 65536 \
  --crystal out/samples/cacuo2-spiral.crystal.toml --force
echo "== tetrahedralize and extract the surface (alpha auto: the spiral cavity becomes a surface)"
$MVIS prep out/sample.h5
echo "== structure channels without a spec (adaptive CNA, centrosymmetry) and the lossless simplified mesh the renders draw"
$MVIS prep out/sample.h5 --structure acna,csp --simplify
echo "== export for other tools (extended XYZ, as ASE and OVITO read it)"
$MVIS export out/sample.h5 --to extxyz -o out/sample.extxyz --force
echo "== export the mesh (tets + surface) for ParaView: VTU and XDMF"
$MVIS export out/sample.h5 --to vtu -o out/sample.vtu --force
$MVIS export out/sample.h5 --to xdmf -o out/sample.xmf --force
echo "== export density grids (density, per species, defect channels) for Blender / ParaView: OpenVDB"
$MVIS export out/sample.h5 --to vdb -o out/sample.vdb --force
echo "== the density isosurface of the .vdb, coloured by defect_scalar (VTK, as ParaView shows it)"
xvfb-run -a /usr/bin/python3 tools/vdb_preview.py out/sample.vdb out/density.png
echo "== defect channel histograms (text and a PNG plot)"
$MVIS stats out/sample.h5 --plot out/defects.png --force > out/defects.txt
echo "== render all five modes at 1024x768 (volume+surface, volume, surface, XRAY, atom-ball), scenes saved beside them"
for MODE in volume-surface volume surface xray atoms; do
  $MVIS render out/sample.h5 -o "out/$MODE.png" --mode $MODE --size 1024x768 --azimuth 20 --force
done
echo "== the Gaussian density isosurface as the stored surface (prep --surface density), drawn in surface mode"
$MVIS prep out/sample.h5 --surface density
$MVIS render out/sample.h5 -o out/surface-density.png --mode surface --size 1024x768 --azimuth 20 --force
echo "== summary"
{ $MVIS info out/sample.h5; echo; echo "Generated samples:"; cat out/samples.txt; } | tee out/summary.txt
$MVIS info --json out/sample.h5 > out/summary.json
echo "== done: out/samples/ (ten samples), out/sample.h5, out/sample.extxyz, out/sample.vtu, out/sample.xmf (+ .xmf.h5), out/sample.vdb, out/density.png, out/defects.png, out/defects.txt, out/{volume-surface,volume,surface,xray,atoms}.png (+ .scene.toml), out/surface-density.png, out/summary.txt, out/summary.json"
