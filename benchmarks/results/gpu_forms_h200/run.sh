#!/bin/bash
# On a GPU machine, from the repository root: three rounds of side-by-side comparisons (the
# models from ../models/, no mujoco needed), each round's log written to $OUT.
#   round1: inverse dynamics with the scanned walk's adjoint form against BASE's dynamics.py;
#           the derivative passes with every pair product a dot (DENSE_PRODUCTS_MIN_LINKS = 0)
#           against the tree's; fused_vmap(backend="xla") against the vmap.
#   round2: fused_vmap(backend="pallas") against the vmap; the XLA program of the contracted Hessian.
#   round3: the first derivatives at n = 7 as the XLA program and as Pallas kernels, in one call.
# Usage: bash benchmarks/results/gpu_forms_h200/run.sh BASE ROUND...
set -u
BASE=$1; shift
export LIE_OPT_MODEL_STORE=benchmarks/results/models PYTHONPATH=.
AB="python benchmarks/results/hessian_blocks_cpu/ab.py"
PASSES="python benchmarks/bench_passes.py --device gpu --batch 65536 --store benchmarks/results/models"
git show $BASE:lie_opt/_src/dynamics.py > /tmp/dynamics_base.py
sed 's/^DENSE_PRODUCTS_MIN_LINKS = .*/DENSE_PRODUCTS_MIN_LINKS = 0/' lie_opt/_src/derivatives.py > /tmp/derivatives_dense.py
for round in "$@"; do
  O=$OUT/$round.txt
  nvidia-smi --query-gpu=name,driver_version --format=csv > $O
  case $round in
    round1)
      for mb in "random_chain_28 65536" "random_chain_64 8192"; do $AB /tmp/dynamics_base.py $mb 20 id >> $O 2>&1; done
      for mb in "random_chain_7 65536" "robot_panda 16384" "random_chain_14 8192" "random_chain_28 2048"; do
        $AB /tmp/derivatives_dense.py $mb 20 full >> $O 2>&1; done
      for m in random_chain_7 robot_panda random_chain_14 random_chain_28; do
        $AB /tmp/derivatives_dense.py $m 65536 20 contracted first >> $O 2>&1; done
      timeout 150 $PASSES --models random_chain_2 random_chain_7 robot_panda --passes id first --fused xla \
        --out $OUT/round1_fused_xla.json >> $O 2>&1 ;;
    round2)
      timeout 230 $PASSES --models random_chain_7 robot_panda --passes id first --fused pallas \
        --out $OUT/round2_fused_pallas.json >> $O 2>&1
      timeout 130 $PASSES --models random_chain_7 --passes contracted --fused xla \
        --out $OUT/round2_fused_xla_contracted.json >> $O 2>&1 ;;
    round3)
      for b in xla pallas; do timeout 110 $PASSES --models random_chain_7 --passes first --fused $b \
        --out $OUT/round3_first7_$b.json >> $O 2>&1; done ;;
  esac
done
