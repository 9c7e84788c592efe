#!/bin/bash
# Inverse dynamics with the joint adjoints in the scanned walk's form (constant stacks applied as
# one product per link) against commit BASE's per-state matrices, side by side in one process
# per model (../hessian_blocks_cpu/ab.py), ROUNDS sweeps. Usage: run.sh BASE ROUNDS > ab.txt
set -eu
BASE=${1:?base commit}; ROUNDS=${2:-2}
export LIE_OPT_MODEL_STORE=benchmarks/results/models PYTHONPATH=.
git show $BASE:lie_opt/_src/dynamics.py > /tmp/dynamics_$BASE.py
echo "# $(date -u +%FT%TZ) $(git rev-parse --short HEAD) against $BASE; $(nproc) cores: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2); $(uptime)"
for r in $(seq $ROUNDS); do
  for mb in "random_chain_28 1024" "random_chain_64 1024" "random_chain_7 1024" "robot_panda 1024"; do
    python benchmarks/results/hessian_blocks_cpu/ab.py /tmp/dynamics_$BASE.py $mb 30 id --reuse-host-memory 2>&1 | grep -v "^W0000\|^I0000"
  done
done
echo "# finished $(date -u +%FT%TZ); $(uptime)"
