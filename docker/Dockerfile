# One image with every CLASP binary; each compose service / pod runs one of them.
# Build from the repository root: docker build -f docker/Dockerfile -t clasp:latest .
FROM debian:12 AS build
WORKDIR /src
COPY scripts/install-deps.sh scripts/install-deps.sh
RUN ./scripts/install-deps.sh
COPY . .
RUN ./scripts/build.sh

FROM debian:12
RUN apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
      libgrpc++1.51 libprotobuf32 libopencv-core406 libopencv-imgproc406 libopencv-imgcodecs406 \
      libopencv-ml406 libode8 libspdlog1.10 libcurl4 libsqlite3-0 \
    && rm -rf /var/lib/apt/lists/*
COPY --from=build /src/build/bin/ /usr/local/bin/
COPY --from=build /src/services/perception/model/ /usr/local/share/clasp/model/
RUN useradd --system --create-home clasp
USER clasp
ENTRYPOINT []
