#!/bin/bash
# Slurm job: import -> prep over all ranks -> a batch of views.
#   sbatch --nodes=4 tools/slurm/mvis.sbatch dump.lammpstrj crystal.toml
# One rank per node, each with every core of its node (--threads), and the
# node's memory split in --mem. The store and its STORE.d/ and STORE.prep/
# must be on a file system all nodes share (prep refuses one that is not).
#SBATCH --job-name=mvis
#SBATCH --ntasks-per-node=1
#SBATCH --cpus-per-task=32
#SBATCH --mem=100G
#SBATCH --time=04:00:00
#SBATCH --output=mvis-%j.log
set -euo pipefail

INPUT=${1:?usage: sbatch mvis.sbatch INPUT [CRYSTAL.toml]}
CRYSTAL=${2:-}
WORK=${MVIS_WORK:-$PWD/mvis-$SLURM_JOB_ID}   # on the shared file system
MVIS=${MVIS:-mvis}
THREADS=${SLURM_CPUS_PER_TASK:-1}
MEM=${MVIS_MEM:-80G}                          # per rank: below --mem of the job
mkdir -p "$WORK"

# import: a plain LAMMPS dump or extxyz is parsed in byte-range shares, one
# per rank; rank 0 builds the store (same bytes as one process)
srun "$MVIS" --threads "$THREADS" --mem "$MEM" import "$INPUT" -o "$WORK/sample.h5" \
  --brick-atoms 262144 ${CRYSTAL:+--crystal "$CRYSTAL"} --force

# prep: the bricks spread over the ranks by cost; rerunning the same line
# after a failure or a time-out resumes per brick
srun "$MVIS" --threads "$THREADS" --mem "$MEM" prep "$WORK/sample.h5" --json > "$WORK/prep.json"

# views: one batch of cameras rendered sort-last over all ranks (each rank
# its run of the bricks, the rays passed rank to rank); rank 0 writes
# view-0000.png ... (same bytes as one process)
printf '[[view]]\nview = "%s"\n' iso +x -x +y -y +z -z > "$WORK/views.toml"
srun "$MVIS" --threads "$THREADS" --mem "$MEM" render "$WORK/sample.h5" -o "$WORK/view.png" \
  --views "$WORK/views.toml" --size 1920x1080 --force
echo "mvis: done -> $WORK"
