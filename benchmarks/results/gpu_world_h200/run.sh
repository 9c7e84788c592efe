#!/bin/bash
# usage: bash run.sh OUTDIR   (run from the repository root on the device machine)
set -u
FINAL=$1; OUT=/tmp/res; mkdir -p $OUT; ROOT=$(pwd); STORE=$ROOT/benchmarks/results/models
export PYTHONUNBUFFERED=1
nvidia-smi > $OUT/nvidia-smi.txt 2>&1
python -c "import jax; print(jax.__version__, jax.devices())"
run() {  # tree tag dtype batch passes... -- models...
  local dir=$1 tag=$2 dt=$3 B=$4; shift 4
  local passes=(); while [ "$1" != "--" ]; do passes+=("$1"); shift; done; shift
  (cd $dir && python benchmarks/bench_passes.py --device gpu --dtype $dt --batch $B --store $STORE \
     --models "$@" --passes "${passes[@]}" --out $OUT/${tag}_${dt}_B${B}_${passes[0]}.json)
}
for dt in float64 float32; do
  echo "=== new $dt $(date -u +%FT%TZ)"
  run $ROOT new $dt 65536 id first contracted -- random_chain_2 random_chain_7 random_chain_14 robot_panda random_chain_28
  run $ROOT new $dt 8192 id first contracted -- random_chain_64
  run $ROOT new $dt 65536 full -- random_chain_2 random_chain_7
  run $ROOT new $dt 16384 full -- robot_panda
  run $ROOT new $dt 8192 full -- random_chain_14
  run $ROOT new $dt 2048 full -- random_chain_28
  tar czf $FINAL/res.tgz -C /tmp res
done
for dt in float64 float32; do
  echo "=== old $dt $(date -u +%FT%TZ)"
  run .snap/old old $dt 65536 contracted -- random_chain_2 random_chain_7 random_chain_14 robot_panda random_chain_28
  run .snap/old old $dt 8192 contracted -- random_chain_64
  run .snap/old old $dt 65536 full -- random_chain_2 random_chain_7
  run .snap/old old $dt 16384 full -- robot_panda
  run .snap/old old $dt 8192 full -- random_chain_14
  run .snap/old old $dt 2048 full -- random_chain_28
  tar czf $FINAL/res.tgz -C /tmp res
done
for dt in float64 float32; do
  echo "=== counts, loop walk, $dt $(date -u +%FT%TZ)"
  (cd $ROOT && python benchmarks/bench_passes.py --device gpu --dtype $dt --batch 1024 --store $STORE --walk loop \
     --cost-only --models random_chain_28 random_chain_64 --passes id first contracted --out $OUT/counts_loop_$dt.json)
  tar czf $FINAL/res.tgz -C /tmp res
done
echo "=== done $(date -u +%FT%TZ)"
