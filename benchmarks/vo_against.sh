#!/bin/bash
# Whole-pipeline speed of this checkout against an older revision, runs alternated.
#
# Usage: bash benchmarks/vo_against.sh REV [ROUNDS] [SYNTH_DIR] [DATA_ROOT]
#
# On a shared or noisy machine frames/s move by 2x from minute to minute; alternating the two
# versions on the same inputs makes their ratio comparable. REV is checked out into a temporary
# git worktree and run with PYTHONPATH pointing at it (same interpreter, same packages).
# SYNTH_DIR must hold 150-frame `sweep` and `drive` folders rendered with
#   python -m pyvslam synth --out SYNTH_DIR/sweep --preset sweep --frames 150
#   python -m pyvslam synth --out SYNTH_DIR/drive --preset drive --frames 150
set -euo pipefail
rev=${1:?usage: vo_against.sh REV [ROUNDS] [SYNTH_DIR] [DATA_ROOT]}
rounds=${2:-3}
synth=${3:-/tmp/pyvslam_synth}
data_root=${4:-$(cd "$(dirname "$0")/../.." && pwd)/shared/data}
here=$(cd "$(dirname "$0")/.." && pwd)
old=$(mktemp -d)/old
git -C "$here" worktree add -f -q --detach "$old" "$rev"
trap 'git -C "$here" worktree remove --force "$old"' EXIT
targets=("$synth/sweep --config realtime_vga" "$synth/drive --config realtime_vga"
         "KITTI/07 --data-root $data_root")
# A fresh worktree has no numba cache: compile its kernels before anything is timed (a first
# timed run would include that and read as half speed).
(cd "$old" && PYTHONPATH="$old" python benchmarks/bench_vo.py ${targets[0]} --frames 30 >/dev/null 2>&1) || true
for round in $(seq "$rounds"); do
  for who in "$rev" today; do
    for target in "${targets[@]}"; do
      if [ "$who" = today ]; then
        out=$(cd "$here" && python benchmarks/bench_vo.py $target 2>&1)
      else
        out=$(cd "$old" && PYTHONPATH="$old" python benchmarks/bench_vo.py $target 2>&1)
      fi
      fps=$(echo "$out" | grep -oE "[0-9.]+ frames/s" || echo "failed")
      ate=$(echo "$out" | grep -oE "ATE RMSE \(Sim3\) [0-9.]+" | grep -oE "[0-9.]+$" || true)
      posed=$(echo "$out" | grep -oE "posed [0-9]+" || true)
      echo "round $round  $who  ${target%% *}  $fps  ATE $ate m  $posed"
    done
  done
done
