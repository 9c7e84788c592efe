#!/bin/bash
# usage: bash benchmarks/run_gpu_fused.sh OUTDIR PHASE...   (from the repository root, on a GPU)
# Each pass as jit(vmap) and as lie_opt.fused_vmap(..., backend="pallas"), side by side
# (bench_passes.py --fused pallas), batch 65,536, on the exported models (no mujoco needed);
# each run under a timeout, the JSON rows and nvidia-smi's report packed into OUTDIR/res.tgz.
# PHASE: id (float64 and float32), id64, id32, first64, first32, contracted (float64 and float32),
# contracted64, mini (a short check: inverse dynamics and the first derivatives in float64 at
# n = 7), sweep (block and warps), sweep2 (two of them), cuts (kernel_ops: one kernel against pieces).
set -u
FINAL=$1; shift; OUT=/tmp/res; mkdir -p $OUT; STORE=benchmarks/results/models
export PYTHONUNBUFFERED=1
nvidia-smi > $OUT/nvidia-smi.txt 2>&1
python -c "import jax; print(jax.__version__, jax.devices())"
run() {  # limit_s dtype pass block warps kernel_ops -- models...
  local lim=$1 dt=$2 p=$3 blk=$4 nw=$5 ko=$6; shift 7
  echo "=== $p $dt block $blk warps $nw kernel_ops $ko: $* $(date -u +%FT%TZ)"
  timeout $lim python benchmarks/bench_passes.py --device gpu --dtype $dt --batch 65536 --store $STORE \
    --models "$@" --passes $p --fused pallas --block $blk --num-warps $nw --kernel-ops $ko \
    --out $OUT/${p}_${dt}_b${blk}_w${nw}_k${ko}_$(echo "$@" | tr ' ' '+').json 2>&1 | grep -v "^W0000\|^I0000"
  tar czf $FINAL/res.tgz -C /tmp res
}
for phase in "$@"; do
  case $phase in
    id) for dt in float64 float32; do run 100 $dt id 128 4 1024 -- random_chain_2 random_chain_7 robot_panda; done ;;
    id64) run 80 float64 id 128 4 1024 -- random_chain_2 random_chain_7 robot_panda ;;
    id32) run 80 float32 id 128 4 1024 -- random_chain_2 random_chain_7 robot_panda ;;
    first64) run 180 float64 first 128 4 1024 -- random_chain_2 random_chain_7 robot_panda ;;
    first32) run 140 float32 first 128 4 1024 -- random_chain_2 random_chain_7 robot_panda ;;
    contracted) for dt in float64 float32; do run 200 $dt contracted 128 4 1024 -- random_chain_2 random_chain_7; done ;;
    contracted64) run 150 float64 contracted 128 4 1024 -- random_chain_7 ;;
    mini) run 70 float64 id 128 4 1024 -- random_chain_7 robot_panda; run 100 float64 first 128 4 1024 -- random_chain_7 ;;
    sweep) for bw in "64 2" "128 2" "256 4" "256 8"; do run 100 float64 id $bw 1024 -- random_chain_7; done ;;
    sweep2) for bw in "64 2" "256 4"; do run 60 float64 id $bw 1024 -- random_chain_7; done ;;
    cuts) for ko in 512 2048 4096; do run 150 float64 first 128 4 $ko -- random_chain_7; done ;;
  esac
done
echo "=== done $(date -u +%FT%TZ)"
