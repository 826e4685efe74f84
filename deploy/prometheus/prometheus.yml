# Prometheus for docker-compose.yml: every Ray node's metrics agent (--metrics-export-port=8080),
# the head by name and the workers through Docker's DNS (one A record per replica). Ray 2.61
# asks for the cluster token on its metrics endpoints: sent as a bearer token from the secret.
global:
  scrape_interval: 10s
  evaluation_interval: 10s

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
