#!/usr/bin/env bash
# install_e2e_test: `cmake --install` of the current build into a temporary prefix, the
# prefix moved elsewhere (the install location removed), then from there, with the working
# directory in an empty temporary directory and a PATH without the build tree:
#   1. the demo (scripts/demo's job: clasp-stack, health of all six services, a task run to
#      success by the clasp CLI) using only the prefix's binaries;
#   2. clasp-perception logs the model it loaded, which must be the moved prefix's;
#   3. with the model deleted from the prefix (and with CLASP_DATA_DIR naming an empty
#      directory), clasp-perception exits 1 with one line naming the path it tried: the
#      source tree's model, still on disk, is not a silent fallback.
#   install_test.sh CMAKE_COMMAND BUILD_DIR SOURCE_DIR
set -euo pipefail
cmake_command="${1:?cmake}"
build_dir="${2:?build dir}"
source_dir="${3:?source dir}"

work="$(mktemp -d /tmp/clasp-install-test-XXXXXX)"
pids=()
cleanup() {
  for pid in "${pids[@]}"; do kill -TERM "$pid" 2>/dev/null || true; done
  rm -rf "$work"
}
trap cleanup EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }

# Install, check the layout, then move the prefix so the path it was installed to is gone.
"$cmake_command" --install "$build_dir" --prefix "$work/staged" >"$work/install.log" ||
  { cat "$work/install.log" >&2; fail "cmake --install"; }
model_name="${CLASP_PERCEPTION_MODEL_NAME:?the model path in the data directory, from ctest}"
# shellcheck disable=SC2086  # the list is space-separated (tests/integration/CMakeLists.txt)
for binary in ${CLASP_INSTALLED_BINARIES:?the installed binaries, from ctest}; do
  [ -x "$work/staged/bin/$binary" ] || fail "bin/$binary not installed"
done
[ -f "$work/staged/share/clasp/$model_name" ] || fail "share/clasp/$model_name not installed"
mv "$work/staged" "$work/moved"
prefix="$work/moved"
run_dir="$work/cwd"
mkdir -p "$run_dir"
cp "$source_dir/scripts/demo" "$work/demo"  # the script alone, away from the source tree
cd "$run_dir"
export PATH="$prefix/bin:/usr/bin:/bin"
unset CLASP_DATA_DIR CLASP_BIN_DIR CLASP_SOURCE_DIR CLASP_BUILD_DIR

# 1. The demo, from the moved prefix only.
if ! CLASP_DEMO_SKIP_BUILD=1 CLASP_BUILD_DIR="$prefix" bash "$work/demo" \
     --artifacts "$run_dir/artifacts" >"$work/demo.log" 2>&1; then
  cat "$work/demo.log" >&2
  fail "the demo from the installed prefix did not succeed"
fi
grep -q "demo: task succeeded" "$work/demo.log" || fail "the demo printed no success"
echo "demo from the installed prefix: task succeeded"

# 2. The model perception loads is the prefix's.
"$prefix/bin/clasp-perception" --port=0 >"$work/perception.log" 2>&1 &
pids+=($!)
for _ in $(seq 1 100); do
  grep -q "listening on" "$work/perception.log" && break
  sleep 0.1
done
kill -TERM "${pids[0]}"
wait "${pids[0]}" || fail "clasp-perception did not stop cleanly: $(cat "$work/perception.log")"
expected="classifier model $prefix/share/clasp/$model_name"
grep -qF "$expected" "$work/perception.log" ||
  fail "expected '$expected' in: $(cat "$work/perception.log")"
echo "clasp-perception loaded $prefix/share/clasp/$model_name"

# 3. A missing model is one clear line naming the path tried, not the source tree's model.
expect_missing() {  # expect_missing TRIED_PATH [ENV=VALUE]
  local tried="$1"; shift
  set +e
  env "$@" "$prefix/bin/clasp-perception" --port=0 >"$work/missing.log" 2>&1
  local code=$?
  set -e
  [ "$code" = 1 ] || fail "exit $code with the model missing: $(cat "$work/missing.log")"
  [ "$(wc -l <"$work/missing.log")" = 1 ] || fail "not one line: $(cat "$work/missing.log")"
  grep -qF "tried $tried" "$work/missing.log" || fail "path not named: $(cat "$work/missing.log")"
  echo "missing model: $(cat "$work/missing.log")"
}
mkdir -p "$work/empty"
expect_missing "$work/empty/$model_name" CLASP_DATA_DIR="$work/empty"
rm "$prefix/share/clasp/$model_name"
expect_missing "$prefix/share/clasp/$model_name"
echo "PASS"
