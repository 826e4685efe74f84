# Ray's cluster launcher on AWS: `ray up deploy/cluster.yaml`, then
#   ray submit deploy/cluster.yaml --  (or)  ray job submit through `ray dashboard deploy/cluster.yaml`
# One pinned image on every node; the head keeps no actors (CPU 0); CPU workers run evaluators,
# collectors and replay actors, GPU workers the learners.
#
# The token: `auth_mode: token` has `ray up` ship your local token (RAY_AUTH_TOKEN, else
# RAY_AUTH_TOKEN_PATH, else ~/.ray/auth_token; `ray get-auth-token --generate` makes one, keep it
# mode 600) to ~/.ray/auth_token on the head, which ships it to the workers, and set RAY_AUTH_MODE
# in every node's start commands. Do not add a file mount of ~/.ray/auth_token yourself: `ray up`
# adds its own, and Docker refuses the same container path twice.
#
# The image: registry.example.com/your-org/... is a placeholder. Build the CUDA image (Dockerfile,
# VARIANT=gpu), push it to a registry of your own that the nodes can pull from, and put its name
# here (and in deploy/kubernetes/, if you use both).
cluster_name: emcluster
auth_mode: token
max_workers: 20
upscaling_speed: 1.0
idle_timeout_minutes: 10

docker:
  image: registry.example.com/your-org/emcluster_dist:0.1.0-ray2.61.0-py311-gpu   # your registry: see above
  container_name: ray_container
  pull_before_run: true
  run_options:
    - --ulimit nofile=65536:65536
    - --shm-size=16g
    - -e RAY_AUTH_MODE=token
    - -e RAY_USAGE_STATS_ENABLED=0
    - -v /runs:/runs             # run directories (see initialization_commands)
    - --security-opt=no-new-privileges

provider:
  type: aws
  region: us-west-2
  availability_zone: us-west-2a,us-west-2b
  cache_stopped_nodes: false

auth:
  ssh_user: ubuntu

file_mounts: {}                  # the auth token is shipped by `ray up` itself (auth_mode above)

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

# /runs on every host, before its container starts, owned by the image's ray user (uid 1000, gid
# 100), and mounted into the container (run_options). As it stands each node has its own /runs,
# which is enough only for a run whose files the driver alone writes (it runs on the head). The
# replay on disk (replay.persist, on by default for replay algorithms: exact resumes) is written by
# each replay actor on its worker, and a resume of a driver on another node reads the same files:
# every node must see them. Mount shared storage there, e.g. EFS (uncomment and put your file
# system's id); without it a run with its replay on disk stops at start with one line (or set
# replay.persist=false):
initialization_commands:
  - sudo mkdir -p /runs
  # - sudo mount -t nfs4 -o nfsvers=4.1,hard,timeo=600 fs-XXXXXXXX.efs.us-west-2.amazonaws.com:/ /runs
  - sudo chown 1000:100 /runs

setup_commands: []

head_start_ray_commands:
  - ray stop
  - >-
    ray start --head --port=6379 --dashboard-host=127.0.0.1 --metrics-export-port=8080
    --autoscaling-config=~/ray_bootstrap_config.yaml --disable-usage-stats

worker_start_ray_commands:
  - ray stop
  - ray start --address=$RAY_HEAD_IP:6379 --metrics-export-port=8080 --disable-usage-stats
