#!/bin/bash
# On a GPU machine, from the repository root: side-by-side comparisons of the derivative passes'
# forms (hessian_blocks_cpu/ab.py, calls alternating; the models from ../models/, no mujoco
# needed), each round's log written to $OUT/ROUND.txt.
#   packed:  this tree's derivatives.py (the packed subtree sums) against BASE_FILE (the one before);
#   sums:    the subtree sums as cumulative sums per run of links on a GPU too
#            (SEGMENT_SUMS_PLATFORMS with "gpu"; "old" in the log) against this tree's choice there,
#            the product with the ancestor mask ("new");
#   v1, v2:  this tree's derivatives.py with v1.patch (v2.patch) applied, against BASE_FILE;
# Run on commit ba34100's tree (the packed sums), BASE_FILE = 8b47e01's derivatives.py:
#   git show 8b47e01:lie_opt/_src/derivatives.py > /tmp/base.py
#   OUT=DIR bash benchmarks/results/gpu_packed_sums/run.sh /tmp/base.py ROUND...
set -u
BASE=$1; shift
export LIE_OPT_MODEL_STORE=benchmarks/results/models PYTHONPATH=.
AB="python benchmarks/results/hessian_blocks_cpu/ab.py"
sed 's/^SEGMENT_SUMS_PLATFORMS = .*/SEGMENT_SUMS_PLATFORMS = ("cpu", "gpu")/' lie_opt/_src/derivatives.py > /tmp/derivatives_sums.py
grep -q '^SEGMENT_SUMS_PLATFORMS = ("cpu", "gpu")$' /tmp/derivatives_sums.py || { echo "no SEGMENT_SUMS_PLATFORMS line"; exit 1; }
for round in "$@"; do
  O=$OUT/$round.txt
  nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $O
  echo "=== $round $(date -u +%FT%TZ)" >> $O
  case $round in
    packed)
      for mb in "random_chain_7 65536" "robot_panda 65536" "random_chain_14 65536" "random_chain_28 16384"; do
        timeout 100 $AB $BASE $mb 20 first contracted >> $O 2>&1; done ;;
    sums)
      for mb in "robot_panda 65536" "random_chain_14 65536" "random_chain_28 16384" "random_chain_64 2048"; do
        timeout 100 $AB /tmp/derivatives_sums.py $mb 20 first contracted >> $O 2>&1; done ;;
    v1|v2)
      cp lie_opt/_src/derivatives.py /tmp/derivatives_tree.py
      patch -s -p1 < benchmarks/results/gpu_packed_sums/$round.patch
      for mb in "robot_panda 65536" "random_chain_14 65536" "random_chain_7 65536" "random_chain_28 16384" \
                "random_chain_64 2048"; do
        timeout 80 $AB $BASE $mb 20 first contracted >> $O 2>&1; done
      cp /tmp/derivatives_tree.py lie_opt/_src/derivatives.py ;;
  esac
  grep -v "^W0000\|^I0000" $O > $O.tmp; mv $O.tmp $O
done
