#!/usr/bin/env bash
# Installs everything CLASP needs to build and test, from Debian 12's packages: the
# toolchain too, since a fresh machine may have only bash and apt. Idempotent: does nothing
# when every package is present. Works as root or through sudo.
#   scripts/install-deps.sh          everything: build, tests, benchmarks, lint, fuzzing
#   scripts/install-deps.sh --demo   only what scripts/demo needs to build its binaries
# On a bare Debian 12 (debootstrap minbase) the full set was 278 packages, 294 MB to
# download, --demo 242 packages, 222 MB (measured before prometheus-cpp-dev and openssl were
# added: a few more). (It was 465 packages, 404 MB with libopencv-dev,
# which depends on every OpenCV module: VTK, Qt, GStreamer, ...)
set -euo pipefail

demo_only=0
case "${1:-}" in
  "") ;;
  --demo) demo_only=1 ;;
  *) echo "usage: scripts/install-deps.sh [--demo]" >&2; exit 2 ;;
esac

packages=(
  # toolchain
  build-essential cmake pkg-config ccache
  # gRPC 1.51 and Protobuf 3.21 (protobuf-compiler-grpc provides grpc_cpp_plugin, which
  # find_package(gRPC CONFIG) checks for); grpc-proto has health.proto / reflection.proto
  libgrpc++-dev protobuf-compiler-grpc protobuf-compiler libprotobuf-dev grpc-proto
  libabsl-dev
  # vision: only the OpenCV modules the code uses (cmake/FindClaspOpenCV.cmake finds them;
  # imgcodecs still brings GDAL, core brings Mesa's libGL), maths, physics
  libopencv-core-dev libopencv-imgproc-dev libopencv-imgcodecs-dev libopencv-ml-dev
  libeigen3-dev libode-dev
  # logging, JSON, HTTP, storage, metrics (Prometheus text on an HTTP port)
  libspdlog-dev nlohmann-json3-dev libcurl4-openssl-dev libsqlite3-dev prometheus-cpp-dev
  # tests (the configure step requires GoogleTest; openssl makes the TLS tests' local CA)
  libgtest-dev libgmock-dev openssl
)
if [ "$demo_only" -eq 0 ]; then
  packages+=(
    # benchmarks (bench/ is built only when this is present)
    libbenchmark-dev
    # the real robot (docs/REAL_ROBOT.md): cameras and video files (videoio) and
    # clasp-calibrate (calib3d, which pulls videoio and highgui/Qt5 through features2d):
    # 109 packages, 51 MB to download, 186 MB installed on top of the rest. Optional at
    # build time (cmake/FindClaspOpenCV.cmake), so --demo and the images go without.
    libopencv-videoio-dev libopencv-calib3d-dev
    # fuzzing (scripts/fuzz): clang with libFuzzer and the sanitizer runtimes
    clang libclang-rt-14-dev
    # lint (scripts/lint: git clang-format and git diff against the base commit)
    clang-format clang-tidy git
  )
fi

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#packages[@]} packages present"
  exit 0
fi

sudo=()
if [ "$(id -u)" -ne 0 ]; then
  if ! command -v sudo >/dev/null 2>&1; then
    echo "install-deps: need root or sudo to install: ${missing[*]}" >&2
    exit 1
  fi
  sudo=(sudo)
fi

echo "install-deps: installing ${missing[*]}"
"${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get update -q
"${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
  "${missing[@]}"
