#!/bin/bash
# usage: bash benchmarks/results/gpu_passes_h200/run.sh OUTDIR PHASE...  (repository root, on a GPU)
# PHASE vmap64 / vmap32: every pass as jit(vmap) at the batches below, float64 / float32;
# PHASE fused: inverse dynamics (both dtypes), first derivatives and the contracted Hessian
# (float64) also as lie_opt.fused_vmap's Pallas kernels (benchmarks/run_gpu_fused.sh's phases).
# The JSON rows and nvidia-smi's report go to OUTDIR/res.tgz.
set -u
FINAL=$1; shift; OUT=/tmp/res; mkdir -p $OUT; STORE=benchmarks/results/models
export PYTHONUNBUFFERED=1
nvidia-smi > $OUT/nvidia-smi.txt 2>&1
python -c "import jax; print(jax.__version__, jax.devices())"
run() {  # dtype batch passes... -- models...
  local dt=$1 B=$2; shift 2
  local passes=(); while [ "$1" != "--" ]; do passes+=("$1"); shift; done; shift
  python benchmarks/bench_passes.py --device gpu --dtype $dt --batch $B --store $STORE \
    --models "$@" --passes "${passes[@]}" --out $OUT/vmap_${dt}_B${B}_${passes[0]}.json 2>&1 | grep -v "^W0000\|^I0000"
}
for phase in "$@"; do
  case $phase in
    vmap64|vmap32)
      dt=float${phase#vmap}; echo "=== vmap $dt $(date -u +%FT%TZ)"
      run $dt 65536 id first contracted -- random_chain_2 random_chain_7 random_chain_14 robot_panda random_chain_28
      run $dt 8192 id first contracted -- random_chain_64
      run $dt 65536 full -- random_chain_2 random_chain_7
      run $dt 16384 full -- robot_panda
      run $dt 8192 full -- random_chain_14
      run $dt 2048 full -- random_chain_28 ;;
    fused)
      echo "=== fused $(date -u +%FT%TZ)"
      bash benchmarks/run_gpu_fused.sh /tmp id first64 contracted64 ;;
  esac
  tar czf $FINAL/res.tgz -C /tmp res
done
echo "=== done $(date -u +%FT%TZ)"
