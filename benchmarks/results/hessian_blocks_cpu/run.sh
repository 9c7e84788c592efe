#!/bin/bash
# A/B of the derivative passes, b8d472f against the working tree, on this machine (see ab.py),
# then the pair products' two forms (products_ab.py).
set -e
cd "$(dirname "$0")/../../.."
export PYTHONPATH=.
git show b8d472f:lie_opt/_src/derivatives.py > /tmp/derivatives_b8d472f.py
AB="python benchmarks/results/hessian_blocks_cpu/ab.py /tmp/derivatives_b8d472f.py"
{
  date -u; lscpu | grep -E "Model name|^CPU\(s\)"; python -c "import jax; print('jax', jax.__version__)"
  for m in random_chain_2 random_chain_7 robot_panda random_chain_14; do $AB $m 1024 15 first contracted full; done
  $AB random_chain_28 1024 9 first contracted
  $AB random_chain_28 128 7 full
  $AB random_chain_64 64 7 first contracted
  $AB random_chain_64 16 5 full
  for n in 2 7 14 28; do python benchmarks/results/hessian_blocks_cpu/products_ab.py random_chain_$n $([ $n = 28 ] && echo 256 || echo 1024) 21; done
} 2>&1 | grep --line-buffered -v -i warn | tee benchmarks/results/hessian_blocks_cpu/ab.txt
