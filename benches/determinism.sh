#!/usr/bin/env bash
# Repeatability and speed of the mapping schedules on the synthetic replays of KITTI 03–06:
# RUNS runs of each sequence with each schedule, each run's trajectory compared byte for byte
# (`cmp`) with the first run of the first deterministic schedule, and a table of frames/s and
# ATE per run (docs/CONCURRENCY.md reports it).
#
#   benches/determinism.sh
#
# Environment: SLAM (the binary; default target/release/slam), POSES (KITTI poses/NN.txt; default
# ../shared/data/kitti/poses), SEQS (default "03 04 05 06"), RUNS (default 3), CORES (a taskset
# list; default: all), BACKENDS (default "cpu"), SCHEDULES (default "lag8 free": lagN is
# `--mapping-lag N`, free is `--mapping-thread`), SEQ_DIR (default /tmp/paper-replays),
# CACHE (`slam run --cache`, where the built-in vocabulary is kept), OUT (default out/determinism).
set -eu
SLAM=${SLAM:-target/release/slam}
[ -x "$SLAM" ] || { echo "no slam binary at $SLAM: cargo build --release -p slam-cli, or set SLAM" >&2; exit 1; }
POSES=${POSES:-../shared/data/kitti/poses}
SEQS=${SEQS:-"03 04 05 06"}
RUNS=${RUNS:-3}
CORES=${CORES:-0-$(( $(nproc) - 1 ))}
BACKENDS=${BACKENDS:-cpu}
SCHEDULES=${SCHEDULES:-"lag8 free"}
SEQ_DIR=${SEQ_DIR:-/tmp/paper-replays}
OUT=${OUT:-out/determinism}
mkdir -p "$SEQ_DIR" "$OUT"
cache=()
[ -n "${CACHE:-}" ] && cache=(--cache "$CACHE")
echo "| sequence | schedule | backend | cores | run | frames/s | ATE m | keyframes | same bytes as the first deterministic run |"
echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"
for n in $SEQS; do
  d="$SEQ_DIR/K$n"
  if [ ! -f "$d/times.txt" ]; then
    [ -f "$POSES/$n.txt" ] || { echo "$POSES/$n.txt: no such poses file (set POSES)" >&2; exit 1; }
    "$SLAM" synth --trajectory "$POSES/$n.txt" --out "$d" > /dev/null
  fi
  first=""
  for schedule in $SCHEDULES; do
    case $schedule in
      lag*) flags=(--mapping-lag "${schedule#lag}") ;;
      free) flags=(--mapping-thread) ;;
      *) echo "unknown schedule $schedule (lagN or free)" >&2; exit 1 ;;
    esac
    for backend in $BACKENDS; do
      for run in $(seq 1 "$RUNS"); do
        o="$OUT/K$n-$schedule-$backend-$CORES-$run"
        taskset -c "$CORES" "$SLAM" run --dataset "$d" --backend "$backend" "${flags[@]}" "${cache[@]}" --out "$o" > "$o.log" 2>&1 \
          || { echo "| K$n | $schedule | $backend | $CORES | $run | failed: $o.log | | | |"; continue; }
        same="—"
        if [ "$schedule" != free ]; then
          if [ -z "$first" ]; then first="$o/trajectory_kitti.txt"; same="(first)";
          elif cmp -s "$first" "$o/trajectory_kitti.txt"; then same=yes; else same=NO; fi
        fi
        python3 - "$o" "K$n" "$schedule" "$backend" "$CORES" "$run" "$same" <<'PY'
import json, sys
o, seq, schedule, backend, cores, run, same = sys.argv[1:]
d = json.load(open(o + "/summary.json"))
ate = (d.get("evaluation") or {}).get("ate_rmse_m")
print(f"| {seq} | {schedule} | {backend} | {cores} | {run} | {d['fps_mean']:.1f} | "
      f"{'—' if ate is None else f'{ate:.3f}'} | {d['keyframes']} | {same} |")
PY
      done
    done
  done
done
