#!/usr/bin/env bash
# Configures and builds CLASP into build/ (or $CLASP_BUILD_DIR) with two jobs ($CLASP_JOBS).
#   scripts/build.sh [TARGET...]   builds only the named targets (default: all)
# A new build tree is Release (-O2, no debug info; see CMakeLists.txt); $CMAKE_BUILD_TYPE
# sets the type (e.g. RelWithDebInfo for debug info). Without it, an existing tree keeps the
# type it was configured with.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${CLASP_BUILD_DIR:-$root/build}"
jobs="${CLASP_JOBS:-2}"
cmake -S "$root" -B "$build" ${CMAKE_BUILD_TYPE:+-DCMAKE_BUILD_TYPE="$CMAKE_BUILD_TYPE"} >/dev/null
if [ $# -gt 0 ]; then
  cmake --build "$build" -j"$jobs" --target "$@"
else
  cmake --build "$build" -j"$jobs"
fi
