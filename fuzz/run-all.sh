#!/bin/bash
# bash fuzz/run-all.sh SECONDS [TARGET...]: runs each target (default: all) for SECONDS on one
# core, its corpus in fuzz/corpus/TARGET grown from fuzz/seeds/TARGET, and prints one line per
# target: executions, seconds, corpus size, and whether it found a crash (in fuzz/artifacts/).
set -u
cd "$(dirname "$0")"
seconds=$1; shift
targets=("$@")
[ ${#targets[@]} -eq 0 ] && targets=(kitti tum euroc settings g2o vocabulary map_file png)
# The binary seeds (PNG images, map files) are generated, not committed.
cargo +nightly run -q --example make_seeds || exit 1
for t in "${targets[@]}"; do
  mkdir -p "corpus/$t" "artifacts/$t"
  log="artifacts/$t/fuzz.log"
  max_len=4096
  [ "$t" = map_file ] && max_len=16384
  cargo +nightly fuzz run -O "$t" "corpus/$t" "seeds/$t" -- \
    -max_total_time="$seconds" -max_len="$max_len" -rss_limit_mb=2048 \
    -artifact_prefix="artifacts/$t/" -print_final_stats=1 >"$log" 2>&1
  rc=$?
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$')
  secs=$(grep -o 'stat::total_time_sec\|Done [0-9]* runs in [0-9]* second' "$log" | tail -1)
  corpus=$(ls "corpus/$t" | wc -l)
  echo "$t: exit $rc, ${execs:-?} executions, ${seconds} s, corpus $corpus files, $(grep -c '^==.*ERROR\|panicked' "$log") crash reports ($log)"
done
