#!/usr/bin/env bash
# The paper's Table IV on the real services: starts clasp-stack with the simulated arm paced in
# wall time (as a real WidowX moves), runs sort-the-table under STREAMING and ASYNC on one
# seeded scene with the analytic reasoner, then again with a modelled VLM latency on every
# reasoner and judger call. Usage:
#   bench/coordinator/table4_stack.sh [build dir, default build] [seed, default 5] [objects, default 10] [LO,HI s, default 2,8]
set -u
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
build="${1:-$root/build}"
seed="${2:-5}"
objects="${3:-10}"
vlm="${4:-2,8}"
. "$root/bench/coordinator/stack.sh"
for latency in "" "$vlm"; do
  start_stack "$build/bin" --sim_real_time --modelled_vlm_latency_s="$latency" || exit 1
  echo "== reasoner/judger: ${latency:-analytic, no added latency}${latency:+ s added per call}"
  "$build/bench/coordinator_stack_latency" --addr="$stack_addr" --seed="$seed" --objects="$objects"
  stop_stack
done
