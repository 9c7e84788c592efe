#!/bin/bash
# On a GPU machine, from the repository root: lie_opt.fused_vmap on passes beyond the Pallas
# kernels' default size (AUTO_PALLAS_MAX_OPS lane operations), each as bench_passes.py's
# side-by-side of the vmap and the fused form, batch 65,536, float64, the models from
# ../models/ (no mujoco needed); JSON rows and logs to $OUT.
#   fused14:  the first derivatives at n = 14 as the XLA program (30,533 lane operations);
#   pallas14: the same as Pallas kernels of at most 4,096 operations each;
#   id28:     inverse dynamics at n = 28 as the XLA program (12,236 operations);
#   contracted9: the contracted Hessian on the Panda as the XLA program (22,013 operations);
#   id14, id14f32, id28f32: inverse dynamics at n = 14 (float64 and float32) and n = 28 (float32)
#            as the XLA program.
# Usage: OUT=DIR bash benchmarks/results/gpu_fused_larger/run.sh ROUND...
set -u
export PYTHONUNBUFFERED=1
P="python benchmarks/bench_passes.py --device gpu --batch 65536 --store benchmarks/results/models"
for round in "$@"; do
  O=$OUT/$round.txt
  nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $O
  echo "=== $round $(date -u +%FT%TZ)" >> $O
  case $round in
    fused14) timeout 240 $P --models random_chain_14 --passes first --fused xla --out $OUT/fused14_first_xla.json >> $O 2>&1 ;;
    pallas14) timeout 200 $P --models random_chain_14 --passes first --fused pallas --kernel-ops 4096 \
                --out $OUT/pallas14_first_k4096.json >> $O 2>&1 ;;
    id28) timeout 150 $P --models random_chain_28 --passes id --fused xla --out $OUT/id28_xla.json >> $O 2>&1 ;;
    contracted9) timeout 180 $P --models robot_panda --passes contracted --fused xla \
                   --out $OUT/contracted_panda_xla.json >> $O 2>&1 ;;
    id14) timeout 150 $P --models random_chain_14 --passes id --fused xla --out $OUT/id14_xla.json >> $O 2>&1 ;;
    id14f32) timeout 150 $P --dtype float32 --models random_chain_14 --passes id --fused xla \
               --out $OUT/id14_xla_float32.json >> $O 2>&1 ;;
    id28f32) timeout 150 $P --dtype float32 --models random_chain_28 --passes id --fused xla \
               --out $OUT/id28_xla_float32.json >> $O 2>&1 ;;
  esac
  echo "=== end $round $(date -u +%FT%TZ)" >> $O
  grep -v "^W0000\|^I0000" $O > $O.tmp; mv $O.tmp $O
done
