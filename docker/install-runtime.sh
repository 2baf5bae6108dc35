#!/bin/sh
# The runtime stage's one setup step, shared by docker/Dockerfile and docker/Dockerfile.runtime:
# installs the libraries of docker/runtime-packages.txt and creates the unprivileged user
# the services run as (uid 10001, fixed so that Kubernetes' runAsUser/fsGroup can name it),
# with the coordinator's data directory owned by it (a named volume mounted there copies it).
#   install-runtime.sh PACKAGES_FILE
set -eu
packages="$(grep -v '^#' "$1" | tr '\n' ' ')"
apt-get update -q
# shellcheck disable=SC2086  # one word per package
DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends $packages
rm -rf /var/lib/apt/lists/*
useradd --system --uid 10001 --user-group --create-home clasp
mkdir -p /home/clasp/data
chown clasp:clasp /home/clasp/data
