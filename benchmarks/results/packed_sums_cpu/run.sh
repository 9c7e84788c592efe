#!/bin/bash
# usage: bash benchmarks/results/packed_sums_cpu/run.sh BASE ROUNDS   (from the repository root)
# The derivative passes of this tree against BASE's derivatives.py, side by side in one process
# per model (hessian_blocks_cpu/ab.py, lie_opt.reuse_host_memory()), float64, logs to log.txt.
set -u
export PYTHONPATH=.
BASE=$1; ROUNDS=$2; DIR=benchmarks/results/packed_sums_cpu
git show $BASE:lie_opt/_src/derivatives.py > /tmp/derivatives_base.py
{
  echo "=== $(git rev-parse --short HEAD) against $BASE, $(date -u +%FT%TZ), $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg)"
  for mb in "random_chain_2 1024" "random_chain_7 1024" "robot_panda 1024" "random_chain_14 1024" \
            "random_chain_28 1024" "random_chain_64 64"; do
    python $DIR/../hessian_blocks_cpu/ab.py /tmp/derivatives_base.py $mb $ROUNDS first contracted --reuse-host-memory
  done
  for mb in "random_chain_7 256" "random_chain_14 64"; do
    python $DIR/../hessian_blocks_cpu/ab.py /tmp/derivatives_base.py $mb 10 full --reuse-host-memory
  done
} 2>&1 | grep -v "^W0000\|^I0000\|Warn\|return load_urdf" | tee -a $DIR/log.txt
