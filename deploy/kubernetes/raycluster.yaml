# A KubeRay RayCluster for emcluster_dist (KubeRay >= 1.1, apiVersion ray.io/v1):
# - head: the driver runs here (num-cpus 0, so no actor lands on it); dashboard and Jobs API on 8265
# - cpu-workers: evaluators, collectors and replay actors
# - gpu-workers: the learners (runtime.learner_gpus asks Ray for GPUs, which only this group has)
# Token authentication: RAY_AUTH_MODE=token on every node, the token from the Secret
# emcluster-ray-token (kubectl create secret generic emcluster-ray-token --from-literal=token=$(openssl rand -hex 32)).
# Run directories live on the ReadWriteMany volume emcluster-runs, mounted at /runs on every node.
apiVersion: ray.io/v1
kind: RayCluster
metadata:
  name: emcluster
  labels:
    app.kubernetes.io/name: emcluster-dist
spec:
  rayVersion: "2.61.0"
  enableInTreeAutoscaling: false
  headGroupSpec:
    serviceType: ClusterIP          # never LoadBalancer: reach it with kubectl port-forward (SECURITY.md)
    rayStartParams:
      num-cpus: "0"
      dashboard-host: "0.0.0.0"
      metrics-export-port: "8080"
      disable-usage-stats: "true"
    template:
      spec:
        containers:
          - name: ray-head
            image: ghcr.io/emcluster-dist/emcluster_dist:0.1.0-ray2.61.0-py311-gpu
            env: &ray-env
              - name: RAY_AUTH_MODE
                value: token
              - name: RAY_AUTH_TOKEN
                valueFrom:
                  secretKeyRef:
                    name: emcluster-ray-token
                    key: token
              - name: RAY_USAGE_STATS_ENABLED
                value: "0"
            ports:
              - {containerPort: 6379, name: gcs}
              - {containerPort: 8265, name: dashboard}
              - {containerPort: 10001, name: client}
              - {containerPort: 8080, name: metrics}
            resources:
              requests: {cpu: "4", memory: 16Gi}
              limits: {cpu: "4", memory: 16Gi}
            volumeMounts: &ray-mounts
              - {name: dshm, mountPath: /dev/shm}
              - {name: runs, mountPath: /runs}
        volumes: &ray-volumes
          - name: dshm                   # Ray's object store: /dev/shm in memory, not the 64 MB default
            emptyDir: {medium: Memory, sizeLimit: 16Gi}
          - name: runs
            persistentVolumeClaim: {claimName: emcluster-runs}
  workerGroupSpecs:
    - groupName: cpu-workers
      replicas: 6
      minReplicas: 1
      maxReplicas: 16
      rayStartParams:
        num-cpus: "16"
        metrics-export-port: "8080"
        disable-usage-stats: "true"
      template:
        spec:
          containers:
            - name: ray-worker
              image: ghcr.io/emcluster-dist/emcluster_dist:0.1.0-ray2.61.0-py311-gpu
              env: *ray-env
              ports:
                - {containerPort: 8080, name: metrics}
              resources:
                requests: {cpu: "16", memory: 64Gi}
                limits: {cpu: "16", memory: 64Gi}
              volumeMounts: *ray-mounts
          volumes: *ray-volumes
    - groupName: gpu-workers
      replicas: 1
      minReplicas: 1
      maxReplicas: 4
      rayStartParams:
        num-cpus: "16"
        num-gpus: "1"
        metrics-export-port: "8080"
        disable-usage-stats: "true"
      template:
        spec:
          containers:
            - name: ray-worker
              image: ghcr.io/emcluster-dist/emcluster_dist:0.1.0-ray2.61.0-py311-gpu
              env: *ray-env
              ports:
                - {containerPort: 8080, name: metrics}
              resources:
                # 4 learners x 0.25 GPU (configs/atari12.yaml) and their replay actors: one GPU,
                # memory for 4 x 12 x 3e5 frames (about 102 GB)
                requests: {cpu: "16", memory: 120Gi, nvidia.com/gpu: "1"}
                limits: {cpu: "16", memory: 120Gi, nvidia.com/gpu: "1"}
              volumeMounts: *ray-mounts
          volumes: *ray-volumes
          tolerations:
            - {key: nvidia.com/gpu, operator: Exists, effect: NoSchedule}
---
# The run directories: checkpoints, metrics, TensorBoard events, persisted replay.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: emcluster-runs
spec:
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 500Gi
