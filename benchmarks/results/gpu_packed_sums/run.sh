#!/bin/bash
# On a GPU machine, from the repository root: side-by-side comparisons of the derivative passes'
# forms (hessian_blocks_cpu/ab.py, calls alternating; the models from ../models/, no mujoco
# needed), each round's log written to $OUT/ROUND.txt.
#   packed:  this tree's derivatives.py (the packed subtree sums) against BASE_FILE (the one before);
#   sums:    the subtree sums as cumulative sums per run of links on a GPU too
#            (SEGMENT_SUMS_PLATFORMS = ("cpu", "gpu"); "old" in the log) against the product with
#            the ancestor mask there (SEGMENT_SUMS_PLATFORMS = ("cpu",); "new"), both this tree's;
#   full:    the same two for the full tensor (Panda, n = 14);
#   v1, v2:  this tree's derivatives.py with v1.patch (v2.patch) applied, against BASE_FILE.
# The packed, first sums and v1/v2 logs ran on commit ba34100's tree (the packed sums), the
# sums_head* logs on 83f0cad's; BASE_FILE = 8b47e01's derivatives.py (rounds sums, full ignore it):
#   git show 8b47e01:lie_opt/_src/derivatives.py > /tmp/base.py
#   OUT=DIR bash benchmarks/results/gpu_packed_sums/run.sh /tmp/base.py ROUND...
set -u
BASE=$1; shift
export LIE_OPT_MODEL_STORE=benchmarks/results/models PYTHONPATH=.
AB="python benchmarks/results/hessian_blocks_cpu/ab.py"
cp lie_opt/_src/derivatives.py /tmp/derivatives_tree.py
sed 's/^SEGMENT_SUMS_PLATFORMS = .*/SEGMENT_SUMS_PLATFORMS = ("cpu", "gpu")/' /tmp/derivatives_tree.py > /tmp/derivatives_sums.py
sed 's/^SEGMENT_SUMS_PLATFORMS = .*/SEGMENT_SUMS_PLATFORMS = ("cpu",)/' /tmp/derivatives_tree.py > /tmp/derivatives_mask.py
grep -q '^SEGMENT_SUMS_PLATFORMS = ("cpu", "gpu")$' /tmp/derivatives_sums.py &&
  grep -q '^SEGMENT_SUMS_PLATFORMS = ("cpu",)$' /tmp/derivatives_mask.py || { echo "no SEGMENT_SUMS_PLATFORMS line"; exit 1; }
for round in "$@"; do
  O=$OUT/$round.txt
  nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $O
  echo "=== $round $(date -u +%FT%TZ)" >> $O
  case $round in
    packed)
      for mb in "random_chain_7 65536" "robot_panda 65536" "random_chain_14 65536" "random_chain_28 16384"; do
        timeout 100 $AB $BASE $mb 20 first contracted >> $O 2>&1; done ;;
    sums)
      cp /tmp/derivatives_mask.py lie_opt/_src/derivatives.py
      for mb in "robot_panda 65536" "random_chain_14 65536" "random_chain_28 16384" "random_chain_64 2048"; do
        timeout 100 $AB /tmp/derivatives_sums.py $mb 20 first contracted >> $O 2>&1; done
      cp /tmp/derivatives_tree.py lie_opt/_src/derivatives.py ;;
    full)
      cp /tmp/derivatives_mask.py lie_opt/_src/derivatives.py
      for mb in "robot_panda 16384" "random_chain_14 8192"; do
        timeout 100 $AB /tmp/derivatives_sums.py $mb 10 full >> $O 2>&1; done
      cp /tmp/derivatives_tree.py lie_opt/_src/derivatives.py ;;
    v1|v2)
      patch -s -p1 < benchmarks/results/gpu_packed_sums/$round.patch || exit 1
      for mb in "robot_panda 65536" "random_chain_14 65536" "random_chain_7 65536" "random_chain_28 16384" \
                "random_chain_64 2048"; do
        timeout 80 $AB $BASE $mb 20 first contracted >> $O 2>&1; done
      cp /tmp/derivatives_tree.py lie_opt/_src/derivatives.py ;;
  esac
  grep -v "^W0000\|^I0000" $O > $O.tmp; mv $O.tmp $O
done
