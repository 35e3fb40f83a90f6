#!/usr/bin/env bash
# Byte-identity check for changes to the defects stage's per-atom code:
# runs `mvis prep` with a reference binary and with the build under test on
# generated samples (several crystals, small bricks so halos matter, LNR and
# per-atom orientation variants, 1 and 2 threads) and compares the per-brick
# raw channel files (STORE.prep/defects-*.bin: site, positional, vacancy,
# extra, neighbours of every atom) byte for byte.
#
# Usage: bench/defects_verify.sh REF_MVIS [NEW_MVIS]
# (REF_MVIS: e.g. a copy of build/release/tools/mvis made before the change)
set -euo pipefail
cd "$(dirname "$0")/.."
REF=$(realpath "$1")
NEW=$(realpath "${2:-build/release/tools/mvis}")
W=bench/work/verify
mkdir -p "$W"
fail=0

# check SAMPLE ATOMS BRICK_ATOMS THREADS [PREP OPTIONS...]
check() {
  local s=$1 n=$2 brick=$3 threads=$4
  shift 4
  local st="$W/$s-$n-$brick.h5"
  if [ ! -f "$st" ]; then
    "$REF" -q gen "$s" --atoms "$n" -o "$W/$s.dump" --force
    "$REF" -q import "$W/$s.dump" -o "$st" --crystal "$W/$s.dump.crystal.toml" --brick-atoms "$brick" --force
    "$REF" -q --threads 2 prep "$st" --no-defects
  fi
  # the reference's files are kept per case (rerun: delete bench/work/verify)
  local ref
  ref="$W/ref-$s-$n-$brick-$threads$(printf '%s' "$*" | tr -c 'A-Za-z0-9.' _)"
  rm -f "$st.prep"/defects-*.bin
  if [ ! -d "$ref" ]; then
    "$REF" -q --threads "$threads" prep "$st" --keep-work --defect-multipliers "1,1,2.$(date +%N)" "$@" > /dev/null
    mkdir -p "$ref.tmp" && mv "$st.prep"/defects-*.bin "$ref.tmp/" && mv "$ref.tmp" "$ref"
  fi
  # a multiplier the store has not seen, so the stage is not skipped as done
  # (it does not enter the raw channels)
  "$NEW" -q --threads "$threads" prep "$st" --keep-work --defect-multipliers "1,1,1.$(date +%N)" "$@" > /dev/null
  local bad=0 k=0
  for f in "$ref"/defects-*.bin; do
    k=$((k + 1))
    cmp -s "$f" "$st.prep/$(basename "$f")" || bad=$((bad + 1))
  done
  rm -f "$st.prep"/defects-*.bin
  echo "$s $n atoms, bricks of $brick, $threads threads $*: $k brick files, $bad differ"
  [ "$bad" = 0 ] || fail=1
}

check fcc 200000 262144 2
check fcc 200000 20000 2
check cu-line-defect 173677 30000 2
check cu-line-defect 173677 30000 1 --fit-orientation
check cu-line-defect 173677 30000 2 --lnr 5.2
check cu-line-defect 173677 30000 2 --defect-tolerance 0.4
check bcc 100000 20000 2
check diamond-vacancy 44982 10000 2
check diamond-a-centers 45005 10000 2 --fit-orientation
check graphite-slided 66576 15000 2
check pd-hydrogen 137549 30000 2
check cacuo2-spiral 199764 40000 2
check nacl-cracked 25725 5000 1
check rocksalt 100000 20000 2 --lnr 8
exit $fail
