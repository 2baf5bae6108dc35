#!/usr/bin/env bash
# Success rate of the whole closed loop on the default pipeline: starts clasp-stack, runs
# "put the <class> in its zone" for each of the 15 classes on two seeded 3-object scenes
# (M = 3 attempts), and prints per-task results and the total. Usage:
#   bench/coordinator/loop_success.sh [build dir, default build]
set -u
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
bin="${1:-$root/build}/bin"
. "$root/bench/coordinator/stack.sh"
start_stack "$bin" || exit 1
trap stop_stack EXIT
addr="$stack_addr"
ok=0
n=0
for c in banana duck lego pear teddy cuboid cylinder semi_cylinder ball triangular \
         hammer scissors screwdriver spatula pliers; do
  for seed in 11 12; do
    n=$((n + 1))
    if out="$("$bin/clasp" --addr="$addr" run "put the $c in its zone" --seed "$seed" \
               --objects 3 --labels "$c,cuboid,duck" 2>&1)"; then
      ok=$((ok + 1))
    fi
    echo "$c seed $seed: $(echo "$out" | tail -n 1 | cut -c1-160)"
  done
done
echo "loop success: $ok / $n"
