#!/bin/bash
# The subtree sums as cumulative sums per segment against commit BASE's product with the
# ancestor mask, the derivative passes side by side in one process per model
# (../hessian_blocks_cpu/ab.py, --reuse-host-memory), ROUNDS sweeps. Usage: run.sh BASE ROUNDS > ab.txt
set -eu
BASE=${1:?base commit}; ROUNDS=${2:-2}
export LIE_OPT_MODEL_STORE=benchmarks/results/models PYTHONPATH=.
git show $BASE:lie_opt/_src/derivatives.py > /tmp/derivatives_$BASE.py
AB="python benchmarks/results/hessian_blocks_cpu/ab.py /tmp/derivatives_$BASE.py"
echo "# $(date -u +%FT%TZ) $(git rev-parse --short HEAD) against $BASE; $(nproc) cores: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2); $(uptime)"
for r in $(seq $ROUNDS); do
  for mb in "random_chain_14 1024" "robot_panda 1024" "random_chain_28 1024" "random_chain_64 64"; do
    $AB $mb 15 first contracted --reuse-host-memory 2>&1 | grep -v "^W0000\|^I0000"
  done
  $AB random_chain_14 210 9 full --reuse-host-memory 2>&1 | grep -v "^W0000\|^I0000"
done
echo "# finished $(date -u +%FT%TZ); $(uptime)"
