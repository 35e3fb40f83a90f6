#!/usr/bin/env bash
# Runs every libFuzzer target of tests/fuzz for SECONDS each (default 60),
# starting from the seed corpus in tests/data/fuzz/TARGET/.
# Usage: tools/fuzz.sh [SECONDS] [TARGET...]
# Builds the "fuzz" preset (clang, ASan + UBSan) into build/fuzz. The
# growing corpus stays in build/fuzz/corpus/TARGET, crashes go to
# build/fuzz/crashes/TARGET/ (copy each into tests/data/fuzz/regress/ with
# a test). Prints executions and CPU seconds per target; exits 1 when any
# target found a crash. FUZZ_JOBS=N runs N targets at a time (default 1;
# .ci/run uses one per core). FUZZ_SEED=N fixes libFuzzer's random seed
# (default: from the clock), FUZZ_TIMEOUT=S fails an input that takes over
# S seconds (default 10; .ci/run gives 60, so a loaded machine cannot fail
# it). Slow inputs that libFuzzer keeps (slow-unit-*) are reported, not
# counted as crashes.
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_EACH=${1:-60}
shift || true
TARGETS=("$@")
[ ${#TARGETS[@]} -eq 0 ] && TARGETS=(lammps-dump lammps-data extxyz poscar cif h5md pos epos apt mvis-text store crystal rng rrng size scene config)
JOBS=${FUZZ_JOBS:-1}
SEED=${FUZZ_SEED:-0}
TIMEOUT=${FUZZ_TIMEOUT:-10}

tools/setup-deps.sh >/dev/null
cmake --preset fuzz >/dev/null
cmake --build --preset fuzz -j "$(nproc)" >/dev/null

B=build/fuzz
# third-party leaks that mvis cannot free (each explained in the file)
export LSAN_OPTIONS="suppressions=$PWD/tests/lsan.supp${LSAN_OPTIONS:+:$LSAN_OPTIONS}"
# reports inside HDF5's own code on damaged files (tests/asan.supp explains);
# malloc returns null for a size no machine has, as in the Release build
# (HDF5 asked for 2^54 bytes on one damaged H5MD file and reported the
# failure), while mvis's own operator new of such a size is still reported
export ASAN_OPTIONS="suppressions=$PWD/tests/asan.supp:allocator_may_return_null=1${ASAN_OPTIONS:+:$ASAN_OPTIONS}"

# fuzz_one TARGET: one libFuzzer run; its exit status in $B/fuzz-TARGET.rc
fuzz_one() {
  local t=$1 rc=0
  local exe="$B/tests/fuzz/fuzz_${t//-/_}" corpus="$B/corpus/$t" crashes="$B/crashes/$t"
  mkdir -p "$corpus" "$crashes"
  # one input must finish within TIMEOUT s and 2 GB; the warnings of the
  # readers (stderr) go to the log with libFuzzer's report
  /usr/bin/time -f "%U %S" -o "$B/fuzz-$t.time" "$exe" -max_total_time="$SECONDS_EACH" -seed="$SEED" \
    -timeout="$TIMEOUT" -rss_limit_mb=2048 \
    -print_final_stats=1 -artifact_prefix="$crashes/" "$corpus" "tests/data/fuzz/$t" >"$B/fuzz-$t.log" 2>&1 || rc=$?
  echo "$rc" > "$B/fuzz-$t.rc"
}

for t in "${TARGETS[@]}"; do
  while [ "$(jobs -rp | wc -l)" -ge "$JOBS" ]; do wait -n || true; done
  fuzz_one "$t" &
done
wait

failed=0
total_execs=0
total_cpu=0
printf '%-12s %10s %8s %s\n' target executions cpu_s crashes
for t in "${TARGETS[@]}"; do
  rc=$(cat "$B/fuzz-$t.rc")
  cpu=$(awk 'END {printf "%.0f", $1 + $2}' "$B/fuzz-$t.time")
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$B/fuzz-$t.log" | tail -1)
  # crash-, leak-, timeout-, oom-: each a failure; slow-unit-: only slow
  n_crash=$(find "$B/crashes/$t" -type f ! -name 'slow-unit-*' | wc -l)
  n_slow=$(find "$B/crashes/$t" -type f -name 'slow-unit-*' | wc -l)
  [ "$n_slow" -eq 0 ] || echo "fuzz: $t kept $n_slow slow input(s) in $B/crashes/$t/ (not a failure)" >&2
  printf '%-12s %10s %8s %s\n' "$t" "${execs:-?}" "$cpu" "$n_crash"
  total_execs=$((total_execs + ${execs:-0}))
  total_cpu=$((total_cpu + cpu))
  if [ "$rc" -ne 0 ] || [ "$n_crash" -ne 0 ]; then
    failed=1
    echo "fuzz: $t found a crash (exit $rc): see $B/fuzz-$t.log and $B/crashes/$t/" >&2
  fi
done
echo "fuzz: $total_execs executions, $total_cpu CPU s over ${#TARGETS[@]} targets, ${SECONDS_EACH} s each"
exit $failed
