# Sourced by the bench scripts: start_stack BIN_DIR [clasp-stack flags...] starts clasp-stack
# on a free port with its data in a fresh temporary directory and waits until the coordinator
# answers; it sets stack_pid, stack_addr and stack_data. stop_stack stops it and removes the
# data.
start_stack() {
  local bin="$1"
  shift
  stack_data="$(mktemp -d /tmp/clasp-bench-XXXXXX)"
  "$bin/clasp-stack" --port=0 --data_dir="$stack_data" "$@" >"$stack_data/stack.log" 2>&1 &
  stack_pid=$!
  stack_addr=""
  for _ in $(seq 1 200); do
    stack_addr="$(sed -n 's/.*listening on \([0-9.:]*\).*/\1/p' "$stack_data/stack.log" | head -n 1)"
    [ -n "$stack_addr" ] && "$bin/clasp" --addr="$stack_addr" list >/dev/null 2>&1 && return 0
    sleep 0.1
  done
  echo "clasp-stack did not come up; its log: $stack_data/stack.log" >&2
  return 1
}

stop_stack() {
  kill -TERM "$stack_pid" 2>/dev/null
  wait "$stack_pid" 2>/dev/null
  rm -rf "$stack_data"
}
