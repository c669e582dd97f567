#!/usr/bin/env bash
# The strategy comparison of docs/comparison.md: the paper's tree with analytic, harris, oracle and random on the
# simulated HSR and Fetch, then the learned grasp network with its success-network check
# (trees/bed_making_learned.yaml); the same seeds for every strategy; one robot per core.
#   bash benchmarks/compare_strategies.sh [ROLLOUTS] [OUT]      (default 20 rollouts into runs/compare)
set -euo pipefail
cd "$(dirname "$0")/.."
N=${1:-20}; OUT=${2:-runs/compare}
export MUJOCO_GL=${MUJOCO_GL:-egl} OMP_NUM_THREADS=1
for robot in hsr fetch; do
  (
    for s in oracle analytic harris random; do
      .venv/bin/bedtask run trees/bed_making.yaml --driver "sim-$robot" --strategy "$s" --rollouts "$N" \
        --seed 0 --out "$OUT/$robot-$s" --resume --quiet
    done
    .venv/bin/bedtask run trees/bed_making_learned.yaml --driver "sim-$robot" --rollouts "$N" --seed 0 \
      --out "$OUT/$robot-learned" --resume --quiet
  ) &
done
wait
.venv/bin/bedtask summary "$OUT"/*-*/
