# A Ray cluster on one Docker host: a head, scalable workers, TensorBoard on the shared runs
# volume, Prometheus scraping every Ray node's metrics (and the head's dashboard and autoscaler
# metrics), Grafana with this system's dashboard and Prometheus with its alert rules.
#
#   umask 077 && mkdir -p deploy/secrets
#   openssl rand -hex 32 > deploy/secrets/ray_token          # the cluster's token (git-ignored)
#   openssl rand -hex 16 > deploy/secrets/grafana_admin_password
#   sudo chgrp 2000 deploy/secrets/* && chmod 640 deploy/secrets/*   # readable by group 2000 only (SECURITY.md)
#   docker compose up -d --build --wait --scale ray-worker=3   # --wait: until the head is healthy
#   docker compose exec ray-head emcluster train atari_smoke --address auto --run-dir /runs/smoke
#
# Every published port binds 127.0.0.1 only (reach them over an SSH tunnel: SECURITY.md); the
# GCS (6379) and client (10001) ports stay on the compose network. Token authentication is on
# for every Ray node, the token read from a secret file, never from the image. Every container
# runs without capabilities and cannot gain privileges (no-new-privileges).
# The project name is the directory's, or `docker compose -p NAME`; the file has no top-level
# `name:` so that Compose v1 reads it too.

x-hardened: &hardened
  security_opt:
    - no-new-privileges:true
  cap_drop:
    - ALL
  group_add:
    - "${SECRETS_GID:-2000}"   # the group that may read deploy/secrets/* (mode 640)

x-ray-node: &ray-node
  <<: *hardened
  image: emcluster_dist:0.1.0-ray2.61.0-py311-cpu     # one pinned tag for every Ray node
  shm_size: 8gb            # Ray's object store lives in /dev/shm (Docker's default is 64 MB)
  environment:
    RAY_AUTH_MODE: token
    RAY_AUTH_TOKEN_PATH: /run/secrets/ray_token
    RAY_USAGE_STATS_ENABLED: "0"
  secrets:
    - ray_token
  volumes:
    - runs:/runs           # run directories: every node reaches them at the same path
  restart: unless-stopped

services:
  ray-head:
    <<: *ray-node
    build:                 # the one build: every other service runs the image built here
      context: .
      args:
        VARIANT: cpu
    hostname: ray-head
    # num-cpus: Ray would otherwise read the host's CPU count inside the container
    command: >
      ray start --head --port=6379 --dashboard-host=0.0.0.0 --dashboard-port=8265
      --metrics-export-port=8080 --num-cpus=${HEAD_CPUS:-2} --disable-usage-stats --block
    healthcheck:           # the GCS through the dashboard's health endpoint (no token needed there)
      test: ["CMD", "python", "-c", "import urllib.request as u; assert b'success' in u.urlopen('http://127.0.0.1:8265/api/gcs_healthz', timeout=5).read()"]
      interval: 5s
      timeout: 10s
      retries: 3
      start_period: 120s
    ports:
      - "127.0.0.1:8265:8265"      # dashboard and Jobs API (ray job submit)

  ray-worker:
    <<: *ray-node
    pull_policy: never             # the image ray-head builds; never looked for in a registry
    command: >
      ray start --address=ray-head:6379 --metrics-export-port=8080
      --num-cpus=${WORKER_CPUS:-4} --disable-usage-stats --block
    depends_on:
      ray-head:
        condition: service_healthy
    deploy:
      replicas: 2                  # or: docker compose up --scale ray-worker=N

  tensorboard:
    <<: *hardened
    image: emcluster_dist:0.1.0-ray2.61.0-py311-cpu
    pull_policy: never
    command: tensorboard --logdir /runs --host 0.0.0.0 --port 6006
    volumes:
      - runs:/runs:ro
    ports:
      - "127.0.0.1:6006:6006"
    depends_on:
      ray-head:
        condition: service_healthy
    restart: unless-stopped

  prometheus:
    <<: *hardened
    image: prom/prometheus:v3.5.0
    command:
      - --config.file=/etc/prometheus/prometheus.yml
      - --storage.tsdb.retention.time=30d
    volumes:
      - ./deploy/prometheus/prometheus.yml:/etc/prometheus/prometheus.yml:ro
      - ./deploy/prometheus/rules.yml:/etc/prometheus/rules.yml:ro
      - prometheus:/prometheus
    secrets:
      - ray_token                  # Ray 2.61's metrics endpoints want the token too
    ports:
      - "127.0.0.1:9090:9090"
    restart: unless-stopped

  grafana:
    <<: *hardened
    image: grafana/grafana:12.1.0
    environment:
      GF_SECURITY_ADMIN_PASSWORD__FILE: /run/secrets/grafana_admin_password
      GF_AUTH_ANONYMOUS_ENABLED: "false"
      GF_USERS_ALLOW_SIGN_UP: "false"
    volumes:
      - ./deploy/grafana/provisioning:/etc/grafana/provisioning:ro
      - ./deploy/grafana/dashboards:/var/lib/grafana/dashboards:ro
      - grafana:/var/lib/grafana
    secrets:
      - grafana_admin_password
    ports:
      - "127.0.0.1:3000:3000"
    depends_on:
      - prometheus
    restart: unless-stopped

secrets:
  ray_token:
    file: ./deploy/secrets/ray_token
  grafana_admin_password:
    file: ./deploy/secrets/grafana_admin_password

volumes:
  runs:
  prometheus:
  grafana:
