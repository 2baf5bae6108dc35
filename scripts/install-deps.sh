#!/usr/bin/env bash
# Installs everything CLASP needs to build and test, from Debian 12's packages: the
# toolchain too, since a fresh machine may have only bash and apt. Idempotent: does nothing
# when every package is present. Works as root or through sudo.
set -euo pipefail

packages=(
  # toolchain
  build-essential cmake pkg-config ccache
  # gRPC 1.51 and Protobuf 3.21 (protobuf-compiler-grpc provides grpc_cpp_plugin, which
  # find_package(gRPC CONFIG) checks for); grpc-proto has health.proto / reflection.proto
  libgrpc++-dev protobuf-compiler-grpc protobuf-compiler libprotobuf-dev grpc-proto
  libabsl-dev
  # vision, maths, physics
  libopencv-dev libeigen3-dev libode-dev
  # logging, JSON, HTTP, storage
  libspdlog-dev nlohmann-json3-dev libcurl4-openssl-dev libsqlite3-dev
  # tests and benchmarks
  libgtest-dev libgmock-dev libbenchmark-dev
  # fuzzing (scripts/fuzz): clang with libFuzzer and the sanitizer runtimes
  clang libclang-rt-14-dev
)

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
