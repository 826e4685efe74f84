# Ray's cluster launcher on AWS: `ray up deploy/cluster.yaml`, then
#   ray submit deploy/cluster.yaml --  (or)  ray job submit through `ray dashboard deploy/cluster.yaml`
# One pinned image on every node; the head keeps no actors (CPU 0); CPU workers run evaluators,
# collectors and replay actors, GPU workers the learners. The token: your local ~/.ray/auth_token
# (ray get-auth-token --generate), copied to every node, with RAY_AUTH_MODE=token.
cluster_name: emcluster
max_workers: 20
upscaling_speed: 1.0
idle_timeout_minutes: 10

docker:
  image: ghcr.io/emcluster-dist/emcluster_dist:0.1.0-ray2.61.0-py311-gpu
  container_name: ray_container
  pull_before_run: true
  run_options:
    - --ulimit nofile=65536:65536
    - --shm-size=16g
    - -e RAY_AUTH_MODE=token
    - -e RAY_AUTH_TOKEN_PATH=/home/ray/.ray/auth_token
    - -e RAY_USAGE_STATS_ENABLED=0

provider:
  type: aws
  region: us-west-2
  availability_zone: us-west-2a,us-west-2b
  cache_stopped_nodes: false

auth:
  ssh_user: ubuntu

file_mounts:
  /home/ray/.ray/auth_token: ~/.ray/auth_token

available_node_types:
  head:
    resources: {CPU: 0}
    node_config:
      InstanceType: m6i.2xlarge
      BlockDeviceMappings:
        - DeviceName: /dev/sda1
          Ebs: {VolumeSize: 500, VolumeType: gp3}
  cpu_worker:
    min_workers: 2
    max_workers: 12
    resources: {}
    node_config:
      InstanceType: c6i.8xlarge
  gpu_worker:
    min_workers: 1
    max_workers: 4
    resources: {}
    node_config:
      InstanceType: g5.8xlarge

head_node_type: head

# The run directory must be on storage every node reaches at the same path when replay.persist
# is on (docs/deploying.md): mount EFS at /runs here.
setup_commands: []

head_start_ray_commands:
  - ray stop
  - >-
    ray start --head --port=6379 --dashboard-host=127.0.0.1 --metrics-export-port=8080
    --autoscaling-config=~/ray_bootstrap_config.yaml --disable-usage-stats

worker_start_ray_commands:
  - ray stop
  - ray start --address=$RAY_HEAD_IP:6379 --metrics-export-port=8080 --disable-usage-stats
