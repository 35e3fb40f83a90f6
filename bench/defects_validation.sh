#!/usr/bin/env bash
# Defects validation against LAMMPS (issue: defect quantification). LAMMPS
# builds an fcc Cu crystal (EAM, Cu_u3.eam from Debian's lammps-data),
# oriented x=[11-2] y=[111] z=[1-10], with a screw dislocation along z
# (b = a/2[1-10], the Volterra displacement), a spherical void, random
# vacancies and octahedral interstitials; relaxes it by energy minimisation
# (conjugate gradient) and dumps it with its own `compute cna/atom`. mvis
# imports that dump with an fcc spec it is not aligned with, runs `prep`
# with `--crystal-orientation auto` (with and without `--fit-orientation`),
# and bench/score_defects.py scores the defect channels against CNA's
# non-FCC atoms: ROC AUC per channel, precision and recall.
#
# Usage: bench/defects_validation.sh [--quick] [--half A]
# Appends a table to bench/RESULTS.md and writes bench/results/defects_validation.csv.
set -euo pipefail
cd "$(dirname "$0")/.."

HALF=45      # half-width of the cube in A (about 61k atoms)
ITERS=400
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) HALF=30; ITERS=150; shift ;;
    --half) HALF="$2"; shift 2 ;;
    *) echo "usage: bench/defects_validation.sh [--quick] [--half A]" >&2; exit 1 ;;
  esac
done
command -v lmp >/dev/null || { echo "lmp not found: run tools/setup-deps.sh" >&2; exit 1; }

source bench/common.sh
bench_setup defects_validation "case,atoms,positives,auc_scalar,auc_positional,auc_vacancy,auc_extra,p_topological,r_topological,best_f1,best_threshold,p_best,r_best"

A=3.615
/usr/bin/python3 bench/lammps_interstitials.py $A "$HALF" 12 7 > "$WORK/interstitials.in"
VOID_C=$(awk -v h="$HALF" 'BEGIN{printf "%g %g %g", 0.4*h, -0.4*h, 0.3*h}')
VOID_R=$(awk -v h="$HALF" 'BEGIN{printf "%g", 0.2*h}')
cat > "$WORK/in.make" <<LMP
units metal
atom_style atomic
boundary s s s
lattice fcc $A orient x 1 1 -2 orient y 1 1 1 orient z 1 -1 0
region box block -$HALF $HALF -$HALF $HALF -$HALF $HALF units box
create_box 1 box
create_atoms 1 box
mass 1 63.546
include $WORK/interstitials.in
variable b equal $A/sqrt(2)
variable uz atom v_b/(2*PI)*atan2(y-0.37,x-0.61)
displace_atoms all move 0 0 v_uz units box
region void sphere $VOID_C $VOID_R units box
delete_atoms region void
region rest sphere $VOID_C $(awk -v r="$VOID_R" 'BEGIN{print r + 5}') units box side out
delete_atoms porosity rest 0.002 48291
pair_style eam
pair_coeff * * /usr/share/lammps/potentials/Cu_u3.eam
min_style cg
minimize 1e-8 1e-8 $ITERS $((ITERS * 10))
compute cna all cna/atom $(awk -v a=$A 'BEGIN{print 0.854 * a}')
dump d all custom 1 $WORK/relaxed.dump id type x y z c_cna
dump_modify d sort id
run 0
LMP
echo "LAMMPS: build, relax ($ITERS CG iterations at most) and classify"
/usr/bin/time -f "%e" -o "$WORK/time.txt" lmp -in "$WORK/in.make" -log "$WORK/lammps.log" -screen none
echo "LAMMPS took $(cat "$WORK/time.txt") s: $(grep -A1 'Energy initial' "$WORK/lammps.log" | tail -1 | xargs)"
$MVIS -q gen fcc --atoms 500 -o "$WORK/fcc.dump" --force
$MVIS -q import "$WORK/relaxed.dump" -o "$WORK/r.h5" --types Cu --crystal "$WORK/fcc.dump.crystal.toml" --force
for mode in "auto" "auto --fit-orientation"; do
  $MVIS -q prep "$WORK/r.h5" --crystal-orientation $mode
  $MVIS -q export "$WORK/r.h5" --to lammps-dump -o "$WORK/scored.dump" --force
  /usr/bin/python3 bench/score_defects.py "$WORK/scored.dump" "orientation $mode" >> "$CSV"
done
N=$(info_field "$WORK/r.h5" atoms)
cat "$CSV"
rm -f "$WORK"/*.dump "$WORK"/*.h5
rm -rf "$WORK"/*.prep

COMMIT=$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- . ':!bench' || echo "+dirty")
/usr/bin/python3 - "$CSV" "$COMMIT" "$(nproc)" "$N" "$HALF" <<'PY' | tee -a bench/RESULTS.md
import csv, datetime, sys
path, commit, cores, n, half = sys.argv[1:6]
print(f"\n### Defects vs LAMMPS CNA, {datetime.date.today()}, {cores} cores, commit {commit}\n")
print(f"Command: `bench/defects_validation.sh` (relaxed EAM Cu, {n} atoms, cube of half-width {half} A: "
      "screw dislocation, void, vacancies, interstitials; positives = CNA non-FCC)\n")
print("| case | atoms | CNA non-FCC | AUC scalar | AUC positional | AUC vacancy | AUC extra | vacancy or extra > 0: precision / recall | best-F1 scalar threshold: F1, precision / recall |")
print("|---|---|---|---|---|---|---|---|---|")
for r in csv.DictReader(open(path)):
    print(f"| {r['case']} | {r['atoms']} | {r['positives']} | {r['auc_scalar']} | {r['auc_positional']} | {r['auc_vacancy']} | "
          f"{r['auc_extra']} | {float(r['p_topological']):.3f} / {float(r['r_topological']):.3f} | "
          f"{float(r['best_f1']):.3f} at > {r['best_threshold']}: {float(r['p_best']):.3f} / {float(r['r_best']):.3f} |")
PY
