# Prometheus for docker-compose.yml. Ray 2.61 asks for the cluster token on every metrics endpoint:
# each job sends it as a bearer token from the secret.
# - ray: every Ray node's metrics agent (--metrics-export-port=8080): Ray's system metrics (nodes,
#   tasks, actors, object store, resources) and this system's emcluster_* metrics (docs/metrics.md),
#   the head by name and the workers through Docker's DNS (one A record per replica)
# - ray-dashboard: the head's dashboard process (ray_dashboard_*, port 44227)
# - ray-autoscaler: the head's autoscaler monitor (autoscaler_*, port 44217)
global:
  scrape_interval: 10s
  evaluation_interval: 10s

rule_files:
  - /etc/prometheus/rules.yml

scrape_configs:
  - job_name: ray
    authorization:
      type: Bearer
      credentials_file: /run/secrets/ray_token
    static_configs:
      - targets: ["ray-head:8080"]
        labels:
          ray_node: head
    dns_sd_configs:
      - names: ["ray-worker"]
        type: A
        port: 8080

  - job_name: ray-dashboard
    authorization:
      type: Bearer
      credentials_file: /run/secrets/ray_token
    static_configs:
      - targets: ["ray-head:44227"]

  - job_name: ray-autoscaler
    authorization:
      type: Bearer
      credentials_file: /run/secrets/ray_token
    static_configs:
      - targets: ["ray-head:44217"]
