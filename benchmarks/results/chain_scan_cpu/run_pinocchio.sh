#!/bin/bash
# usage: bash benchmarks/results/chain_scan_cpu/run_pinocchio.sh OLD_TREE OUTDIR   (from the repository root)
# bench_derivatives.py against Pinocchio's C++ loop, on OLD_TREE (a `git archive COMMIT lie_opt
# benchmarks` unpacked there) and on this tree, one after the other.
set -eu
for tree in "$1" .; do
  tag=$([ "$tree" = . ] && echo new || echo old)
  for spec in "--ns 7 28 --batch 1024 --robots panda" "--ns 64 --batch 64"; do
    echo "=== $tag $spec ($(date -u +%FT%TZ))"
    python $tree/benchmarks/bench_derivatives.py $spec --repeats 5 --max-loop-autodiff 2 \
      --max-autodiff-tensor 7 --compiler-options lie_opt --out $2/derivatives_${tag}_$(echo $spec | cut -d' ' -f2 ).json \
      2>&1 | grep -v "^W0000\|^I0000\|Warn"
  done
done
