#!/bin/bash
# usage: bash run.sh OUTDIR: the scan and loop walks side by side at n = 28, 64 on the GPU
set -u
FINAL=$1; OUT=/tmp/res2; mkdir -p $OUT; STORE=$(pwd)/benchmarks/results/models
export PYTHONUNBUFFERED=1
nvidia-smi > $OUT/nvidia-smi.txt 2>&1
for dt in float64 float32; do
  for walk in scan loop; do
    echo "=== $walk $dt $(date -u +%FT%TZ)"
    python benchmarks/bench_passes.py --device gpu --dtype $dt --batch 65536 --store $STORE --walk $walk \
      --models random_chain_28 --passes id first contracted --out $OUT/walk_${walk}_${dt}_n28.json
    python benchmarks/bench_passes.py --device gpu --dtype $dt --batch 8192 --store $STORE --walk $walk \
      --models random_chain_64 --passes id first contracted --out $OUT/walk_${walk}_${dt}_n64.json
    tar czf $FINAL/res2.tgz -C /tmp res2
  done
done
echo "=== done $(date -u +%FT%TZ)"
