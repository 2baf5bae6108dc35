#!/usr/bin/env bash
# readme_examples_test: runs every ```sh block of README.md that uses the built binaries
# (lines starting `build/bin/`) as written, with two substitutions only: `build/` becomes this
# build tree, and the example port 50060 a free one (tests use ports picked at run time). Each
# block runs with `set -e` in an empty directory and must exit 0 within its time limit; a
# README that no longer has such a block fails too (the test would silently test nothing).
#   readme_examples_test.sh SOURCE_DIR BUILD_DIR
set -euo pipefail
source_dir="${1:?source dir}"
build_dir="${2:?build dir}"
readme="$source_dir/README.md"
work="$(mktemp -d /tmp/clasp-readme-test-XXXXXX)"
trap 'kill $(jobs -p) 2>/dev/null || true; rm -rf "$work"' EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }

# The blocks, one file each: block-1.sh, block-2.sh, ...
awk -v out="$work/block" '
  /^```sh$/ { n++; inside = 1; uses = 0; text = ""; next }
  /^```$/ && inside { inside = 0; if (uses) { f = out "-" n ".sh"; printf "%s", text > f; close(f) } next }
  inside { text = text $0 "\n"; if ($0 ~ /^build\/bin\//) uses = 1 }
' "$readme"
shopt -s nullglob
blocks=("$work"/block-*.sh)
[ ${#blocks[@]} -gt 0 ] || fail "README.md has no sh block using build/bin/"

# A port nothing listens on: bash's /dev/tcp connect fails for a free one.
free_port() {
  local p
  for _ in $(seq 1 50); do
    p=$((20000 + RANDOM % 30000))
    if ! (exec 3<>"/dev/tcp/127.0.0.1/$p") 2>/dev/null; then echo "$p"; return; fi
  done
  fail "no free port found"
}

for block in "${blocks[@]}"; do
  port="$(free_port)"
  sed -e "s#^build/#$build_dir/#" -e "s#50060#$port#g" "$block" >"$block.run"
  echo "--- $(basename "$block") (port $port)"
  cat "$block.run"
  run_dir="$work/cwd-$(basename "$block" .sh)"
  mkdir -p "$run_dir"
  if ! (cd "$run_dir" && timeout 180 bash -e "$block.run") >"$block.log" 2>&1; then
    cat "$block.log" >&2
    fail "$(basename "$block") of README.md failed (output above)"
  fi
  tail -n 5 "$block.log"
done
echo "PASS: ${#blocks[@]} README example block(s)"
