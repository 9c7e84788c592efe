#!/bin/bash
# usage: bash benchmarks/results/unit_jets_cpu/run.sh OLD_COMMIT ROUNDS  (repository root, on a CPU)
# The derivative passes of this tree against OLD_COMMIT's lie_opt/_src/derivatives.py, side by
# side in one process per model (../hessian_blocks_cpu/ab.py), the whole sweep ROUNDS times in
# fresh processes; logs to ab_run<k>.txt here.
set -eu
OLD=$1; ROUNDS=$2; HERE=benchmarks/results/unit_jets_cpu
git show $OLD:lie_opt/_src/derivatives.py > /tmp/derivatives_$OLD.py
export PYTHONPATH=. LIE_OPT_MODEL_STORE=benchmarks/results/models
for k in $(seq 1 $ROUNDS); do
  { uptime
    for mb in "random_chain_2 1024" "random_chain_7 1024" "robot_panda 1024" "random_chain_14 1024" "random_chain_28 1024" "random_chain_64 64"; do
      python benchmarks/results/hessian_blocks_cpu/ab.py /tmp/derivatives_$OLD.py $mb 9 first contracted 2>&1 | grep -v Warn
    done
    for mb in "random_chain_14 256" "random_chain_28 64" "random_chain_64 8"; do
      python benchmarks/results/hessian_blocks_cpu/ab.py /tmp/derivatives_$OLD.py $mb 9 full 2>&1 | grep -v Warn
    done
    for mb in "random_chain_2 1024" "random_chain_7 1024" "robot_panda 1024"; do
      python benchmarks/results/hessian_blocks_cpu/ab.py /tmp/derivatives_$OLD.py $mb 9 full 2>&1 | grep -v Warn
    done
    uptime; } > $HERE/ab_run$k.txt
done
