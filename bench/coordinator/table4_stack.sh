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
for latency in "" "$vlm"; do
  data="$(mktemp -d /tmp/clasp-table4-XXXXXX)"
  log="$data/stack.log"
  "$build/bin/clasp-stack" --port=0 --data_dir="$data" --sim_real_time \
    --modelled_vlm_latency_s="$latency" >"$log" 2>&1 &
  pid=$!
  addr=""
  for _ in $(seq 1 200); do
    addr="$(sed -n 's/.*listening on \([0-9.:]*\).*/\1/p' "$log" | head -n 1)"
    [ -n "$addr" ] && "$build/bin/clasp" --addr="$addr" list >/dev/null 2>&1 && break
    sleep 0.1
  done
  echo "== reasoner/judger: ${latency:-analytic, no added latency}${latency:+ s added per call}"
  "$build/bench/coordinator_stack_latency" --addr="$addr" --seed="$seed" --objects="$objects"
  kill -TERM "$pid" 2>/dev/null
  wait "$pid" 2>/dev/null
  rm -rf "$data"
done
