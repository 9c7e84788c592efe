#!/bin/bash
# usage: bash benchmarks/results/hessian_blocks_cpu/run_pinocchio.sh [OUTDIR [FLAG...]]   (from the repository root)
# bench_derivatives.py with Pinocchio's C++ loop side by side, on this tree; the JSONs go to
# OUTDIR (default: this folder); FLAGs (e.g. --reuse-host-memory) go to bench_derivatives.py.
set -eu
OUT=${1:-benchmarks/results/hessian_blocks_cpu}; shift || true
for spec in "--ns 2 7 14 28 --batch 1024 --robots panda" "--ns 64 --batch 64"; do
  echo "=== $spec ($(date -u +%FT%TZ))"
  python benchmarks/bench_derivatives.py $spec --repeats 5 --max-loop-autodiff 2 \
    --max-autodiff-tensor 7 --compiler-options lie_opt "$@" \
    --out $OUT/derivatives_$(echo $spec | cut -d' ' -f2).json \
    2>&1 | grep -v "^W0000\|^I0000\|Warn"
done
