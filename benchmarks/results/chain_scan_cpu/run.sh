#!/bin/bash
# usage: bash benchmarks/results/chain_scan_cpu/run.sh OLD_TREE   (from the repository root)
# walk_ab.py (the scanned and the unrolled walk side by side in one process) on OLD_TREE's
# lie_opt (a `git archive COMMIT lie_opt` unpacked there) and on this tree's, alternating, twice.
set -eu
AB=benchmarks/results/pinocchio_cpu_walk/walk_ab.py
for round in 1 2; do
  for tree in "$1" .; do
    echo "=== round $round, lie_opt from $tree ($(date -u +%FT%TZ))"
    PYTHONPATH=$tree python $AB 2>&1 | grep -v "^W0000\|^I0000\|Warn"
  done
done
