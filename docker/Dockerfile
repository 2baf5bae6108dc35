# One image with every CLASP binary; each compose service / pod runs one of them.
# Full build from the sources (about as long as a cold build: ~17 min on 2 cores), from the
# repository root:
#   docker build -f docker/Dockerfile -t clasp:latest .
#   podman build --network host -f docker/Dockerfile -t clasp:latest .
# scripts/compose-test instead builds the same runtime stage from a host-built install tree
# (docker/Dockerfile.runtime); docs/DEPLOY.md compares the two.
ARG BASE_IMAGE=docker.io/library/debian:12

FROM ${BASE_IMAGE} AS build
WORKDIR /src
COPY scripts/install-deps.sh scripts/install-deps.sh
RUN ./scripts/install-deps.sh --demo
COPY . .
# Only the installed binaries (not the tests or benchmarks), then `cmake --install`.
RUN CLASP_BUILD_DIR=/build ./scripts/build.sh clasp_installed_binaries \
    && cmake --install /build --prefix /opt/clasp --strip

# The runtime stage: the same as docker/Dockerfile.runtime's.
FROM ${BASE_IMAGE}
COPY docker/runtime-packages.txt docker/install-runtime.sh /tmp/clasp/
RUN /tmp/clasp/install-runtime.sh /tmp/clasp/runtime-packages.txt && rm -rf /tmp/clasp
COPY --from=build /opt/clasp/ /usr/local/
USER clasp
WORKDIR /home/clasp
ENTRYPOINT []
