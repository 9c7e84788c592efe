#!/bin/bash
# The command `lie-opt run CASE --method newton --no-figures` cold (empty cache) and again, under
# three compile settings, alternating, two rounds; one line per command: round, case, setting,
# cold|again, wall seconds, the summary row. Run from the repository root with lie_opt installed:
#     CASES="closed_chain rower two_link" bash benchmarks/results/cold_start_cpu/cli_levels_ab.sh
D="--xla_disable_hlo_passes=while-loop-invariant-code-motion,simplify-while-loops"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for round in 1 2; do
for c in ${CASES:-closed_chain rower two_link}; do
for v in O0D O1D O2; do
  case $v in
    O0D) flags=""; arg="--fast-compile";;
    O1D) flags="--xla_backend_optimization_level=1 $D"; arg="--optimize";;
    O2) flags=""; arg="--optimize";;
  esac
  rm -rf "$tmp/run"; mkdir -p "$tmp/run"
  for k in cold again; do
    t0=$(date +%s.%N)
    XLA_FLAGS="$flags" LIE_OPT_CACHE_DIR="$tmp/run/cache" python -m lie_opt run "$c" --method newton \
      --no-figures $arg --out "$tmp/run/out" > "$tmp/run/log.txt" 2>&1
    t1=$(date +%s.%N)
    echo "$round $c $v $k $(echo "$t1 - $t0" | bc) | $(grep '^newton ' "$tmp/run/log.txt")"
  done
done; done; done
