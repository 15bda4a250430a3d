# A local pulvinus cluster: one master and a scalable worker service, the
# run directory on a named volume.
#
#   export PULVINUS_TOKEN=$(od -An -N16 -tx1 /dev/urandom | tr -d ' \n')
#   docker compose -p pulvinus -f deploy/docker/compose.yaml up --build --scale worker=4
#   docker compose -p pulvinus -f deploy/docker/compose.yaml exec master master health
#
# PULVINUS_EVALUATIONS (default 46 000), PULVINUS_SEED (0) and
# PULVINUS_WORKERS (the worker service's replicas, 2) set the run; the
# same with podman-compose, which deploy/ci/test-compose.sh runs for real.
#
# The master resumes its run when restarted (--resume-existing); `docker
# compose stop` sends SIGTERM, which stops it after the current round.
services:
  master:
    build:
      context: ../..
      dockerfile: deploy/docker/Dockerfile
    image: pulvinus:latest
    command:
      - run
      - --out
      - /runs/run
      - --resume-existing
      - --evaluations
      - ${PULVINUS_EVALUATIONS:-46000}
      - --seed
      - ${PULVINUS_SEED:-0}
      - --workers
      - "0"
      - --listen
      - 0.0.0.0:50051
    environment:
      PULVINUS_TOKEN: ${PULVINUS_TOKEN:?set PULVINUS_TOKEN to the workers' shared secret}
    volumes:
      - runs:/runs
    healthcheck:
      test: ["CMD", "master", "health", "--url", "http://127.0.0.1:50051"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 5s
    stop_signal: SIGTERM
    stop_grace_period: 2m
    restart: on-failure

  worker:
    image: pulvinus:latest
    entrypoint: ["worker"]
    command: ["--master", "http://master:50051", "--retry-seconds", "300"]
    environment:
      PULVINUS_TOKEN: ${PULVINUS_TOKEN:?set PULVINUS_TOKEN to the workers' shared secret}
    depends_on:
      master:
        condition: service_healthy
    deploy:
      replicas: ${PULVINUS_WORKERS:-2}
    stop_signal: SIGTERM
    restart: on-failure

volumes:
  runs: {}
