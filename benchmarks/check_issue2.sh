#!/usr/bin/env bash
# The measurements of the foundation issue: modes of one plan (10 seeds), closed-loop
# success (20 episodes) and the MPPI step time beside pytorch_mppi's, same machine.
set -uo pipefail
cd "$(dirname "$0")/.."
V=.venv/bin/vimpc
for p in paets cem; do
  for s in 0 1 2 3 4 5 6 7 8 9; do
    $V plan --task pointmass_obstacles --planner $p --seed $s --json
  done
done
for p in cem mppi pets paets; do
  $V run --task pointmass_obstacles --planner $p --episodes 20 --json
done
$V bench --only mppi_pointmass_k1000_h30 --json
if [ -x benchmarks/peers/.venv/bin/python ]; then
  benchmarks/peers/.venv/bin/python benchmarks/peers/pytorch_mppi_pointmass.py --cases mppi_pointmass_k1000_h30
fi
