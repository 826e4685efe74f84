# A KubeRay RayCluster for emcluster_dist. Needs KubeRay >= 1.6.0 (apiVersion ray.io/v1, and
# spec.authOptions with a secretName of your own; checked against the v1.7 CRDs):
# - head: the driver runs here (num-cpus 0, so no actor lands on it); dashboard and Jobs API on 8265
# - cpu-workers: evaluators, collectors and replay actors
# - gpu-workers: the learners (runtime.learner_gpus asks Ray for GPUs, which only this group has)
#
# Token authentication: authOptions below. KubeRay sets RAY_AUTH_MODE=token and RAY_AUTH_TOKEN (from
# the Secret emcluster-ray-token, key auth_token) on every Ray container, the RayJob submitter among
# them, and its own dashboard client sends the token too (without it a RayJob is marked Failed once
# the operator's status calls get 401). Create the Secret from a file, so the token never appears
# in a process list or the shell history:
#   openssl rand -hex 32 > ray_token && chmod 600 ray_token
#   kubectl create secret generic emcluster-ray-token --from-file=auth_token=ray_token && rm ray_token
#
# The image: registry.example.com/your-org/... is a placeholder. Build the CUDA image (Dockerfile,
# VARIANT=gpu), push it to a registry of your own that the nodes pull from, and put its name in
# every `image:` here and in rayjob.yaml (a test checks they are one).
#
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
  authOptions:
    mode: token
    secretName: emcluster-ray-token      # key auth_token, as KubeRay expects
  headGroupSpec:
    serviceType: ClusterIP          # never LoadBalancer: reach it with kubectl port-forward (SECURITY.md)
    rayStartParams:
      num-cpus: "0"
      dashboard-host: "0.0.0.0"
      metrics-export-port: "8080"
      disable-usage-stats: "true"
    template:
      metadata:
        labels:
          app.kubernetes.io/name: emcluster-dist
      spec:
        automountServiceAccountToken: false      # nothing in a Ray pod calls the Kubernetes API
        securityContext: &pod-security
          runAsNonRoot: true
          runAsUser: 1000                # the image's ray user
          runAsGroup: 100
          fsGroup: 100                   # /runs (the volume) writable by ray
          seccompProfile: {type: RuntimeDefault}
        containers:
          - name: ray-head
            image: registry.example.com/your-org/emcluster_dist:0.1.0-ray2.61.0-py311-gpu
            env: &ray-env
              - name: RAY_USAGE_STATS_ENABLED
                value: "0"
            securityContext: &container-security
              allowPrivilegeEscalation: false
              capabilities: {drop: [ALL]}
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
        metadata:
          labels:
            app.kubernetes.io/name: emcluster-dist
        spec:
          automountServiceAccountToken: false
          securityContext: *pod-security
          containers:
            - name: ray-worker
              image: registry.example.com/your-org/emcluster_dist:0.1.0-ray2.61.0-py311-gpu
              env: *ray-env
              securityContext: *container-security
              ports:
                - {containerPort: 8080, name: metrics}
              resources:
                requests: {cpu: "16", memory: 64Gi}
                limits: {cpu: "16", memory: 64Gi}
              volumeMounts: *ray-mounts
          volumes: *ray-volumes
    # two GPU workers: `emcluster bench plan atari12 --cluster deploy/kubernetes/raycluster.yaml`
    # places the four policy groups (a learner at 0.25 GPU beside its 24 GiB replay actor) three on
    # the first and one on the second; one worker's 84 GiB of Ray memory (70% of 120 GiB) holds three
    - groupName: gpu-workers
      replicas: 2
      minReplicas: 2
      maxReplicas: 4
      rayStartParams:
        num-cpus: "16"
        num-gpus: "1"
        metrics-export-port: "8080"
        disable-usage-stats: "true"
      template:
        metadata:
          labels:
            app.kubernetes.io/name: emcluster-dist
        spec:
          automountServiceAccountToken: false
          securityContext: *pod-security
          containers:
            - name: ray-worker
              image: registry.example.com/your-org/emcluster_dist:0.1.0-ray2.61.0-py311-gpu
              env: *ray-env
              securityContext: *container-security
              ports:
                - {containerPort: 8080, name: metrics}
              resources:
                # up to 4 learners x 0.25 GPU (configs/atari12.yaml) on the GPU; memory for three
                # policy groups' replay actors (24 GiB each) in Ray's 70% of the pod's memory
                requests: {cpu: "16", memory: 120Gi, nvidia.com/gpu: "1"}
                limits: {cpu: "16", memory: 120Gi, nvidia.com/gpu: "1"}
              volumeMounts: *ray-mounts
          volumes: *ray-volumes
          tolerations:
            - {key: nvidia.com/gpu, operator: Exists, effect: NoSchedule}
---
# The run directories: checkpoints, metrics, TensorBoard events, persisted replay. Every node mounts
# it, so it must be ReadWriteMany, which the common default classes (gp2/gp3 EBS, GCE PD, Azure Disk,
# local-path) are not: a claim on them stays Pending. Set storageClassName to an RWX-capable class of
# your cluster: efs-sc (AWS EFS CSI), filestore (GKE Filestore CSI), azurefile-csi (Azure Files),
# nfs-client (NFS subdir provisioner), cephfs (Rook), ... (`kubectl get storageclass` lists yours).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: emcluster-runs
spec:
  storageClassName: efs-sc          # <- an RWX-capable class of your cluster (see above)
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 500Gi
---
# Who may reach the cluster's pods: each other (Ray's GCS, object transfer and worker ports), the
# job submitter (the Jobs API), the KubeRay operator (dashboard status calls) and Prometheus (the
# metrics port), each from its own namespace only: a pod elsewhere that merely carries the
# operator's or Prometheus's label gets nothing. Out of the pods: each other and the cluster's DNS
# only (no autoscaler runs, so nothing needs the Kubernetes API; the /runs volume is mounted by the
# node, not reached by the pods). Anyone reaching a Ray port can run code on the cluster
# (SECURITY.md); kubectl port-forward still works. Needs a CNI that enforces NetworkPolicy (Calico,
# Cilium, ...). Set the two namespaces (ray-system, monitoring) to your installation's.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: emcluster-ray
spec:
  podSelector:
    matchLabels:
      ray.io/cluster: emcluster
  policyTypes: [Ingress, Egress]
  ingress:
    - from:
        - podSelector:
            matchLabels:
              ray.io/cluster: emcluster
    - from:
        - podSelector:
            matchLabels:
              app.kubernetes.io/component: emcluster-job-submitter
        - namespaceSelector:
            matchLabels: {kubernetes.io/metadata.name: ray-system}      # <- the KubeRay operator's namespace
          podSelector:
            matchLabels:
              app.kubernetes.io/name: kuberay-operator
      ports:
        - {protocol: TCP, port: 8265}
    - from:
        - namespaceSelector:
            matchLabels: {kubernetes.io/metadata.name: monitoring}      # <- Prometheus's namespace
          podSelector:
            matchLabels:
              app.kubernetes.io/name: prometheus
      ports:
        - {protocol: TCP, port: 8080}
  egress:
    - to:
        - podSelector:
            matchLabels:
              ray.io/cluster: emcluster
    - to:
        - namespaceSelector:
            matchLabels: {kubernetes.io/metadata.name: kube-system}
          podSelector:
            matchLabels: {k8s-app: kube-dns}
      ports:
        - {protocol: UDP, port: 53}
        - {protocol: TCP, port: 53}
