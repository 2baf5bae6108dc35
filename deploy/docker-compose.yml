# The CLASP stack as one container per service on a private network. Each service listens
# on 0.0.0.0 inside its container; only the coordinator is published, on loopback.
#   docker compose -f deploy/docker-compose.yml up --build
version: "3.8"

x-service: &service
  image: clasp:latest
  build:
    context: ..
    dockerfile: docker/Dockerfile
  restart: unless-stopped
  stop_grace_period: 10s

services:
  simulator:
    <<: *service
    command: ["clasp-simulator", "--host=0.0.0.0", "--port=50051"]
    healthcheck:
      test: ["CMD", "clasp-health-probe", "--addr=127.0.0.1:50051"]
      interval: 5s
      retries: 5
  controller:
    <<: *service
    command: ["clasp-controller", "--host=0.0.0.0", "--port=50052", "--arm=sim",
              "--sim=simulator:50051"]
    healthcheck:
      test: ["CMD", "clasp-health-probe", "--addr=127.0.0.1:50052"]
      interval: 5s
      retries: 5
    depends_on:
      simulator:
        condition: service_healthy
  perception:
    <<: *service
    command: ["clasp-perception", "--host=0.0.0.0", "--port=50053",
              "--model=/usr/local/share/clasp/model/classifier.yml.gz"]
    healthcheck:
      test: ["CMD", "clasp-health-probe", "--addr=127.0.0.1:50053"]
      interval: 5s
      retries: 5
  reasoner:
    <<: *service
    command: ["clasp-reasoner", "--host=0.0.0.0", "--port=50054"]
    healthcheck:
      test: ["CMD", "clasp-health-probe", "--addr=127.0.0.1:50054"]
      interval: 5s
      retries: 5
  judger:
    <<: *service
    command: ["clasp-judger", "--host=0.0.0.0", "--port=50055"]
    healthcheck:
      test: ["CMD", "clasp-health-probe", "--addr=127.0.0.1:50055"]
      interval: 5s
      retries: 5
  coordinator:
    <<: *service
    command: ["clasp-coordinator", "--host=0.0.0.0", "--port=50050",
              "--simulator=simulator:50051", "--controller=controller:50052",
              "--perception=perception:50053", "--reasoner=reasoner:50054",
              "--judger=judger:50055", "--data_dir=/home/clasp/data"]
    ports:
      - "127.0.0.1:50050:50050"
    volumes:
      - coordinator-data:/home/clasp/data
    healthcheck:
      test: ["CMD", "clasp-health-probe", "--addr=127.0.0.1:50050"]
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
