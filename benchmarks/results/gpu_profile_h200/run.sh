#!/bin/bash
O=${OUT:-/tmp}/profile_gpu.txt
nvidia-smi --query-gpu=name,driver_version --format=csv > $O
python -c "import jax; print('jax', jax.__version__)" >> $O
S="--device gpu --store benchmarks/results/models --top 25"
for a in "id random_chain_7 --batch 65536" "first random_chain_7 --batch 65536" "first random_chain_14 --batch 65536" \
         "contracted random_chain_14 --batch 65536" "full random_chain_7 --batch 65536" "full random_chain_14 --batch 8192"; do
  echo "=== $a" >> $O
  timeout 120 python benchmarks/profile_pass.py $a $S 2>&1 | grep -v "^W0000\|^I0000" >> $O
done
echo "finished $(date -u +%FT%TZ)" >> $O
