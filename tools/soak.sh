#!/usr/bin/env bash
# The whole pipeline N times (default 10) on random samples with random
# brick sizes, thread counts and --mem: gen, import, prep, verify, render,
# export. Each round also checks the determinism invariants: the same
# sample imported and prepped with other brick-independent settings (1
# thread vs N threads, another --mem) gives the same store datasets and the
# same image bytes, and `mvis verify` passes.
# Usage: tools/soak.sh [N] [MVIS]   (MVIS defaults to build/ci/tools/mvis)
set -euo pipefail
cd "$(dirname "$0")/.."
N=${1:-10}
MVIS=${2:-build/ci/tools/mvis}
W=$(mktemp -d)
trap 'rm -rf "$W"' EXIT
# pick VAR CHOICES...: sets VAR in this shell (bash 5 reseeds $RANDOM in
# every $(...) subshell, so picks made there ignored MVIS_SOAK_SEED)
pick() { local -n out=$1; shift; local a=("$@"); out=${a[RANDOM % ${#a[@]}]}; }
RANDOM=${MVIS_SOAK_SEED:-24}
for ((i = 1; i <= N; i++)); do
  pick sample fcc bcc rocksalt random diamond-vacancy cu-line-defect sponge qdot
  pick atoms 3000 8000 20000
  pick bricks 500 2000 8000
  pick threads 1 2 3
  pick mem 64M 256M 2G
  seed=$RANDOM
  # a sample without a lattice writes no spec: the last round's must not
  # be taken for its
  rm -f "$W/s.dump.crystal.toml"
  "$MVIS" -q gen "$sample" --atoms "$atoms" --seed "$seed" -o "$W/s.dump" --force
  crystal=()
  [ -f "$W/s.dump.crystal.toml" ] && crystal=(--crystal "$W/s.dump.crystal.toml")
  for run in a b; do
    t=$threads m=$mem
    [ $run = b ] && t=1 m=2G
    # the same paths in both runs: the files name their inputs
    rm -rf "$W/s.h5" "$W/s.h5.d"
    "$MVIS" -q --threads "$t" --mem "$m" import "$W/s.dump" -o "$W/s.h5" --brick-atoms "$bricks" "${crystal[@]}"
    "$MVIS" -q --threads "$t" --mem "$m" prep "$W/s.h5" --alpha 3
    "$MVIS" -q verify "$W/s.h5"
    "$MVIS" -q --threads "$t" render "$W/s.h5" -o "$W/s.png" --size 160x120 --force
    "$MVIS" -q export "$W/s.h5" --to extxyz -o "$W/s.extxyz" --force
    rm -rf "$W/$run.h5" "$W/$run.h5.d"
    mv "$W/s.h5" "$W/$run.h5"
    mv "$W/s.h5.d" "$W/$run.h5.d"
    mv "$W/s.png" "$W/$run.png"
    mv "$W/s.extxyz" "$W/$run.extxyz"
  done
  for ext in png extxyz; do
    cmp -s "$W/a.$ext" "$W/b.$ext" || { echo "soak: round $i ($sample $atoms atoms, bricks $bricks, threads $threads, --mem $mem, seed $seed): $ext differs between $threads threads/--mem $mem and 1 thread/2G" >&2; exit 1; }
  done
  /usr/bin/python3 - "$W/a.h5" "$W/b.h5" <<'PY'
import sys, h5py, numpy as np
def walk(path):
    out = {}
    def visit(g, pre):
        for k in g:
            try:
                o = g[k]
            except KeyError:
                continue
            if isinstance(o, h5py.Dataset):
                out[pre + "/" + k] = o[()]
            else:
                visit(o, pre + "/" + k)
    with h5py.File(path, "r") as f:
        visit(f, "")
    return out
a, b = walk(sys.argv[1]), walk(sys.argv[2])
bad = sorted(k for k in a.keys() | b.keys() if k not in a or k not in b or not np.array_equal(a[k], b[k]))
if bad:
    sys.exit(f"soak: datasets differ between the runs: {bad[:5]}")
PY
  echo "soak: round $i/$N clean ($sample, $atoms atoms, bricks of $bricks, $threads threads, --mem $mem, seed $seed)"
done
echo "soak: $N rounds clean"
