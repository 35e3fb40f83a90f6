#!/usr/bin/env bash
# Defects validation against LAMMPS on a periodic sample (issue 17). LAMMPS
# builds an fcc Cu crystal (EAM, Cu_u3.eam from Debian's lammps-data),
# oriented x=[11-2] y=[111] z=[1-10], in a box of whole lattice repeats,
# periodic along x, y and z (`boundary p p p`), with a spherical void that
# crosses the x = 0 face (deleted at its centre and at its image), random
# vacancies and octahedral interstitials anywhere (next to the faces too);
# relaxes it by energy minimisation (conjugate gradient, the box fixed) and
# dumps it with its own `compute cna/atom` and `compute centro/atom`. mvis
# imports the periodic dump with an fcc spec it is not aligned with, runs
# `prep --crystal-orientation auto` (with and without `--fit-orientation`),
# and bench/score_defects.py scores the defect channels over ALL atoms
# against CNA's non-FCC atoms and against centro/atom > 0.5 A^2, with the
# default LNR and with LNR = CNA's cutoff (0.854 a, the first shell only).
#
# Usage: bench/defects_validation_periodic.sh [--quick] [--repeats NX NY NZ]
# Appends a table to bench/RESULTS.md and writes
# bench/results/defects_validation_periodic.csv.
set -euo pipefail
cd "$(dirname "$0")/.."

NX=20; NY=14; NZ=34  # lattice repeats: about 88 A a side, 57120 atoms before the defects
ITERS=400
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) NX=12; NY=8; NZ=20; ITERS=150; shift ;;
    --repeats) NX="$2"; NY="$3"; NZ="$4"; shift 4 ;;
    *) echo "usage: bench/defects_validation_periodic.sh [--quick] [--repeats NX NY NZ]" >&2; exit 1 ;;
  esac
done
command -v lmp >/dev/null || { echo "lmp not found: run tools/setup-deps.sh" >&2; exit 1; }

source bench/common.sh
bench_setup defects_validation_periodic "case,atoms,positives,auc_scalar,auc_positional,auc_vacancy,auc_extra,p_topological,r_topological,best_f1,best_threshold,p_best,r_best"

A=3.615
# the repeat lengths of the oriented fcc lattice: a/2 [11-2], a [111],
# a/2 [1-10] (LAMMPS' lattice spacings for this orientation are the rotated
# unit cell's extents, 4a/sqrt(6) along x, which is no repeat: a box of
# those leaves a stacking fault at the x faces)
read -r LX LY LZ < <(awk -v a=$A -v x=$NX -v y=$NY -v z=$NZ 'BEGIN{printf "%.10g %.10g %.10g\n", x*a*sqrt(6)/2, y*a*sqrt(3), z*a*sqrt(2)/2}')
VOID_R=$(awk -v l="$LY" 'BEGIN{printf "%g", 0.17*l}')
read -r VX VY VZ < <(awk -v x="$LX" -v y="$LY" -v z="$LZ" 'BEGIN{printf "%g %g %g\n", 0.05*x, 0.6*y, 0.4*z}')
/usr/bin/python3 bench/lammps_interstitials.py $A 0 12 7 "$LX" "$LY" "$LZ" "$VX" "$VY" "$VZ" "$VOID_R" > "$WORK/interstitials.in"
cat > "$WORK/in.make" <<LMP
units metal
atom_style atomic
boundary p p p
lattice fcc $A orient x 1 1 -2 orient y 1 1 1 orient z 1 -1 0
region box block 0 $LX 0 $LY 0 $LZ units box
create_box 1 box
create_atoms 1 box
mass 1 63.546
include $WORK/interstitials.in
region v1 sphere $VX $VY $VZ $VOID_R units box
region v2 sphere $(awk -v c="$VX" -v l="$LX" 'BEGIN{print c + l}') $VY $VZ $VOID_R units box
region void union 2 v1 v2
delete_atoms region void
region r1 sphere $VX $VY $VZ $(awk -v r="$VOID_R" 'BEGIN{print r + 5}') units box side out
region r2 sphere $(awk -v c="$VX" -v l="$LX" 'BEGIN{print c + l}') $VY $VZ $(awk -v r="$VOID_R" 'BEGIN{print r + 5}') units box side out
region rest intersect 2 r1 r2
delete_atoms porosity rest 0.002 48291
pair_style eam
pair_coeff * * /usr/share/lammps/potentials/Cu_u3.eam
min_style cg
minimize 1e-8 1e-8 $ITERS $((ITERS * 10))
compute cna all cna/atom $(awk -v a=$A 'BEGIN{print 0.854 * a}')
compute centro all centro/atom fcc
dump d all custom 1 $WORK/relaxed.dump id type x y z c_cna c_centro
dump_modify d sort id
run 0
LMP
echo "LAMMPS: build, relax ($ITERS CG iterations at most) and classify"
/usr/bin/time -f "%e" -o "$WORK/time.txt" lmp -in "$WORK/in.make" -log "$WORK/lammps.log" -screen none
echo "LAMMPS took $(cat "$WORK/time.txt") s: $(grep -A1 'Energy initial' "$WORK/lammps.log" | tail -1 | xargs)"
$MVIS -q gen fcc --atoms 500 -o "$WORK/fcc.dump" --force
$MVIS -q import "$WORK/relaxed.dump" -o "$WORK/r.h5" --types Cu --crystal "$WORK/fcc.dump.crystal.toml" --force
# the default LNR (the fcc cell edge a: first and second shells) and CNA's
# own first-shell cutoff 0.854 a
LNR1=$(awk -v a=$A 'BEGIN{print 0.854 * a}')
for mode in "auto" "auto --fit-orientation" "auto --lnr $LNR1" "auto --fit-orientation --lnr $LNR1"; do
  $MVIS -q prep "$WORK/r.h5" --crystal-orientation $mode
  $MVIS -q export "$WORK/r.h5" --to lammps-dump -o "$WORK/scored.dump" --force
  for ref in cna centro:0.5; do
    /usr/bin/python3 bench/score_defects.py "$WORK/scored.dump" "orientation $mode vs $ref" 8 "$ref" | grep " all," >> "$CSV"
  done
done
N=$(info_field "$WORK/r.h5" atoms)
cat "$CSV"
rm -f "$WORK"/*.dump "$WORK"/*.h5
rm -rf "$WORK"/*.prep "$WORK"/*.h5.d

COMMIT=$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- . ':!bench' || echo "+dirty")
/usr/bin/python3 - "$CSV" "$COMMIT" "$(nproc)" "$N" "$NX x $NY x $NZ" <<'PY' | tee -a bench/RESULTS.md
import csv, datetime, sys
path, commit, cores, n, reps = sys.argv[1:6]
print(f"\n### Defects vs LAMMPS CNA and centro/atom, periodic sample, {datetime.date.today()}, {cores} cores, commit {commit}\n")
print(f"Command: `bench/defects_validation_periodic.sh` (relaxed EAM Cu, {n} atoms, {reps} lattice repeats, boundary p p p: "
      "a void across the x = 0 face, vacancies, interstitials; scored over all atoms; positives = CNA non-FCC, "
      "or centro/atom > 0.5 A^2)\n")
print("| case | atoms | positives | AUC scalar | AUC positional | AUC vacancy | AUC extra | vacancy or extra > 0: precision / recall | best-F1 scalar threshold: F1, precision / recall |")
print("|---|---|---|---|---|---|---|---|---|")
for r in csv.DictReader(open(path)):
    print(f"| {r['case']} | {r['atoms']} | {r['positives']} | {r['auc_scalar']} | {r['auc_positional']} | {r['auc_vacancy']} | "
          f"{r['auc_extra']} | {float(r['p_topological']):.3f} / {float(r['r_topological']):.3f} | "
          f"{float(r['best_f1']):.3f} at > {r['best_threshold']}: {float(r['p_best']):.3f} / {float(r['r_best']):.3f} |")
PY
