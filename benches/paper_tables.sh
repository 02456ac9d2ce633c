#!/usr/bin/env bash
# The paper's Tables I and II on the synthetic replays of KITTI 03–06, with the CPU restricted to
# a few cores (the paper's Jetson TX2 has 6), as docs/RESULTS.md reports them.
#
#   benches/paper_tables.sh [STEP...]      steps: t1 t1lock t1thread t2 t2thread t1mono t1monothread
#                                          t2mono (default t1)
#
# Environment: SLAM (the binary; default target/release/slam, else `slam` on PATH), POSES (KITTI
# poses/NN.txt; default ../shared/data/kitti/poses), SEQS (default "03 04 05 06"), CORES (a
# taskset list; default 0-5), RUNS (default 1), FRAMES (only the first N frames of each
# sequence), SEQ_DIR (where replays are rendered; default /tmp/paper-replays), OUT (default
# out/paper-tables; one folder per step).
#
#   t1        Table I, local BAs lagged 8 frames beside tracking (--mapping-lag 8; all versions
#             give the same trajectory)
#   t1lock    Table I, local mapping in lock-step (the default)
#   t1thread  Table I, local mapping on its own thread (ORB-SLAM2's layout)
#   t2        Table II at 10 Hz, lagged 8 frames (takes each sequence's length in real time)
#   t2thread  Table II at 10 Hz, free mapping thread
#   t1mono    Table I, monocular (which maps in lock-step)
#   t1monothread  Table I, monocular, mapping thread
#   t2mono    Table II, monocular, mapping thread
set -eu
SLAM=${SLAM:-$( [ -x target/release/slam ] && echo target/release/slam || command -v slam || true )}
[ -n "$SLAM" ] || { echo "no slam binary: cargo build --release -p slam-cli, or set SLAM" >&2; exit 1; }
POSES=${POSES:-../shared/data/kitti/poses}
SEQS=${SEQS:-"03 04 05 06"}
CORES=${CORES:-0-5}
RUNS=${RUNS:-1}
SEQ_DIR=${SEQ_DIR:-/tmp/paper-replays}
OUT=${OUT:-out/paper-tables}
mkdir -p "$SEQ_DIR" "$OUT"
dirs=()
for n in $SEQS; do
  [ -f "$POSES/$n.txt" ] || { echo "$POSES/$n.txt: no such poses file (set POSES)" >&2; exit 1; }
  d="$SEQ_DIR/K$n"
  if [ ! -f "$d/times.txt" ]; then
    start=$(date +%s)
    "$SLAM" synth --trajectory "$POSES/$n.txt" --out "$d" > /dev/null
    echo "rendered $d in $(( $(date +%s) - start )) s"
  fi
  dirs+=("$d")
done
frames=()
[ -n "${FRAMES:-}" ] && frames=(--frames "$FRAMES")
for step in "${@:-t1}"; do
  case $step in
    t1) args=(--tables 1 --mapping-lag 8) ;;
    t1lock) args=(--tables 1) ;;
    t2) args=(--tables 2 --mapping-lag 8) ;;
    t1thread) args=(--tables 1 --mapping-thread) ;;
    t2thread) args=(--tables 2 --mapping-thread) ;;
    t1mono) args=(--modes mono --tables 1) ;;
    t1monothread) args=(--modes mono --tables 1 --mapping-thread) ;;
    t2mono) args=(--modes mono --tables 2 --mapping-thread) ;;
    *) echo "unknown step $step (t1 t1lock t1thread t2 t2thread t1mono t1monothread t2mono)" >&2; exit 1 ;;
  esac
  start=$(date +%s)
  mkdir -p "$OUT/$step"
  taskset -c "$CORES" "$SLAM" bench paper --sequences "${dirs[@]}" --runs "$RUNS" "${args[@]}" "${frames[@]}" \
    --out "$OUT/$step" > "$OUT/$step/log.txt" 2>&1 || { echo "$step failed: $OUT/$step/log.txt" >&2; }
  echo "== $step: $(( $(date +%s) - start )) s on cores $CORES"
  cat "$OUT/$step"/table*.md 2>/dev/null || tail -5 "$OUT/$step/log.txt"
done
