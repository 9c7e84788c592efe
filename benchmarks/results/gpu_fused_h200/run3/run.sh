#!/bin/bash
# usage (from the repository root): bash run.sh PHASE...  with OUT set (the device tool sets it)
# A/B on one GPU: commit 4160d5b (unpacked under .snap/gpuAB/old by `git archive 4160d5b lie_opt
# benchmarks`) against the working tree sent, each pass timed against its own jit(vmap)
set -u; R=/tmp/res; mkdir -p $R; export PYTHONUNBUFFERED=1
nvidia-smi > $R/nvidia-smi.txt 2>&1
python -c "import jax; print(jax.__version__, jax.devices())"
run() { local tag=$1 dir=$2 lim=$3; shift 3; echo "=== $tag $* $(date -u +%FT%TZ)"
  timeout $lim python $dir/benchmarks/bench_passes.py --device gpu --batch 65536 --store benchmarks/results/models \
    "$@" --out $R/$tag.json 2>&1 | grep -v "^W0000\|^I0000"; tar czf $OUT/res.tgz -C /tmp res; }
F="--fused pallas"
for phase in "$@"; do case $phase in
  ab) run old_first7 .snap/gpuAB/old 110 $F --models random_chain_7 --passes first
      run new_first7 . 110 $F --models random_chain_7 --passes first ;;
  ko) run new_first7_k512 . 110 $F --models random_chain_7 --passes first --kernel-ops 512
      run new_first7_k256 . 110 $F --models random_chain_7 --passes first --kernel-ops 256 ;;
  big) run new_first7_B262k . 120 $F --models random_chain_7 --passes first --batch 262144 ;;
  walk) for t in old new; do d=$([ $t = old ] && echo .snap/gpuAB/old || echo .)
          run ${t}_walk28 $d 60 --models random_chain_28 --passes id first
          run ${t}_walk64 $d 60 --models random_chain_64 --passes id --batch 8192
          run ${t}_walkpanda $d 60 --models robot_panda --passes id --walk scan; done ;;
  ab32) run old_first7_f32 .snap/gpuAB/old 100 $F --models random_chain_7 --passes first --dtype float32
        run new_first7_f32 . 100 $F --models random_chain_7 --passes first --dtype float32 ;;
  n14) run new_n14 . 200 $F --models random_chain_14 --passes id first ;;
  panda) run new_panda . 120 $F --models robot_panda --passes id first ;;
  con) run new_con7 . 150 $F --models random_chain_7 --passes contracted ;;
esac; done
echo "=== done $(date -u +%FT%TZ)"
