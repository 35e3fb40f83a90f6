# Sourced by the bench scripts (from the repository root): a release build,
# the work folder and CSV, and the timing helper they share.

# bench_setup NAME HEADER: builds the release preset, sets MVIS, WORK
# (bench/work/NAME) and CSV (bench/results/NAME.csv, started with HEADER).
bench_setup() {
  cmake --preset release >/dev/null
  cmake --build --preset release -j "$(nproc)" >/dev/null
  MVIS=build/release/tools/mvis
  WORK="bench/work/$1"
  mkdir -p "$WORK" bench/results
  CSV="bench/results/$1.csv"
  echo "$2" > "$CSV"
}

# measure LABEL ATOMS COMMAND...: runs COMMAND $RUNS times under
# /usr/bin/time and appends "LABEL,ATOMS,run,seconds,peak_rss_kb" rows.
measure() {
  local label="$1" n="$2"; shift 2
  for r in $(seq "$RUNS"); do
    sync
    /usr/bin/time -f "%e %M" -o "$WORK/time.txt" "$@" > /dev/null
    read -r t rss < "$WORK/time.txt"
    echo "$label,$n,$r,$t,$rss" >> "$CSV"
    echo "$label run $r: $t s, peak RSS $((rss / 1024)) MiB"
  done
}
