#!/usr/bin/env bash
# Configures and builds CLASP into build/ (or $CLASP_BUILD_DIR) with two jobs.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${CLASP_BUILD_DIR:-$root/build}"
jobs="${CLASP_JOBS:-2}"
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE="${CMAKE_BUILD_TYPE:-RelWithDebInfo}" >/dev/null
cmake --build "$build" -j"$jobs"
