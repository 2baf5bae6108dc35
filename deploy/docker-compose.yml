# The CLASP stack as one container per service on a private network. Each service listens
# on 0.0.0.0 inside its container; only the coordinator is published, on loopback, at
# ${CLASP_COORDINATOR_PORT} (default 50050). The image is ${CLASP_IMAGE} (default
# clasp:latest): docker/Dockerfile (full build) or docker/Dockerfile.runtime (from a
# host-built install tree); scripts/compose-test builds it, runs the stack and checks it.
#   docker compose -f deploy/docker-compose.yml up --build
#   podman-compose -f deploy/docker-compose.yml up -d        (image built beforehand)
# podman-compose 1.0.3 does not wait for `condition: service_healthy`: every service
# tolerates a dependency that starts later (docs/DEPLOY.md).
version: "3.8"

# Every service serves Prometheus metrics at :9464/metrics on the compose network (scrape
# simulator:9464, controller:9464, ...; nothing is published on the host: docs/METRICS.md).
x-service: &service
  image: ${CLASP_IMAGE:-clasp:latest}
  expose: ["9464"]
  build:
    context: ..
    dockerfile: docker/Dockerfile
  restart: unless-stopped
  stop_grace_period: 10s

services:
  simulator:
    <<: *service
    command: ["clasp-simulator", "--host=0.0.0.0", "--port=50051", "--metrics_port=9464"]
    healthcheck:
      test: ["CMD", "clasp-health-probe", "--addr=127.0.0.1:50051",
             "--service=clasp.v1.SimulatorService"]
      interval: 5s
      retries: 5
  controller:
    <<: *service
    command: ["clasp-controller", "--host=0.0.0.0", "--port=50052", "--metrics_port=9464", "--arm=sim",
              "--sim=simulator:50051"]
    healthcheck:
      test: ["CMD", "clasp-health-probe", "--addr=127.0.0.1:50052",
             "--service=clasp.v1.ControllerService"]
      interval: 5s
      retries: 5
    depends_on:
      simulator:
        condition: service_healthy
  perception:
    <<: *service
    # The classifier model is the installed one (/usr/local/share/clasp/perception/).
    command: ["clasp-perception", "--host=0.0.0.0", "--port=50053", "--metrics_port=9464"]
    healthcheck:
      test: ["CMD", "clasp-health-probe", "--addr=127.0.0.1:50053",
             "--service=clasp.v1.PerceptionService"]
      interval: 5s
      retries: 5
  reasoner:
    <<: *service
    command: ["clasp-reasoner", "--host=0.0.0.0", "--port=50054", "--metrics_port=9464"]
    healthcheck:
      test: ["CMD", "clasp-health-probe", "--addr=127.0.0.1:50054",
             "--service=clasp.v1.ReasonerService"]
      interval: 5s
      retries: 5
  judger:
    <<: *service
    command: ["clasp-judger", "--host=0.0.0.0", "--port=50055", "--metrics_port=9464"]
    healthcheck:
      test: ["CMD", "clasp-health-probe", "--addr=127.0.0.1:50055",
             "--service=clasp.v1.JudgerService"]
      interval: 5s
      retries: 5
  coordinator:
    <<: *service
    command: ["clasp-coordinator", "--host=0.0.0.0", "--port=50050", "--metrics_port=9464",
              "--simulator=simulator:50051", "--controller=controller:50052",
              "--perception=perception:50053", "--reasoner=reasoner:50054",
              "--judger=judger:50055", "--data_dir=/home/clasp/data"]
    ports:
      - "127.0.0.1:${CLASP_COORDINATOR_PORT:-50050}:50050"
    volumes:
      - coordinator-data:/home/clasp/data
    healthcheck:
      test: ["CMD", "clasp-health-probe", "--addr=127.0.0.1:50050",
             "--service=clasp.v1.CoordinatorService"]
      interval: 5s
      retries: 5
    depends_on:
      controller:
        condition: service_healthy
      perception:
        condition: service_healthy
      reasoner:
        condition: service_healthy
      judger:
        condition: service_healthy

volumes:
  coordinator-data:
