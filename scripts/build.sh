#!/usr/bin/env bash
# Configures and builds CLASP into build/ (or $CLASP_BUILD_DIR) with two jobs ($CLASP_JOBS),
# with Ninja for a new tree when `ninja` is on PATH (else Unix Makefiles).
#   scripts/build.sh [TARGET...]   builds only the named targets (default: all)
# A new build tree is Release (-O2, no debug info; see CMakeLists.txt); $CMAKE_BUILD_TYPE
# sets the type (e.g. RelWithDebInfo for debug info). Without it, an existing tree keeps the
# type it was configured with.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${CLASP_BUILD_DIR:-$root/build}"
jobs="${CLASP_JOBS:-2}"
# A new tree uses Ninja when it is installed (a no-change rebuild: see docs/PERFORMANCE.md);
# an existing tree keeps the generator it was made with (CMake cannot switch it in place).
generator=()
if [ ! -f "$build/CMakeCache.txt" ] && command -v ninja >/dev/null 2>&1; then
  generator=(-G Ninja)
fi
cmake -S "$root" -B "$build" "${generator[@]}" \
  ${CMAKE_BUILD_TYPE:+-DCMAKE_BUILD_TYPE="$CMAKE_BUILD_TYPE"} >/dev/null
if [ $# -gt 0 ]; then
  cmake --build "$build" -j"$jobs" --target "$@"
else
  cmake --build "$build" -j"$jobs"
fi
