# The paper's Atari job (configs/atari12.yaml) as a KubeRay RayJob on the RayCluster of
# raycluster.yaml (clusterSelector: the cluster stays up after the job, so a --resume can follow).
# kubectl apply -f deploy/kubernetes/raycluster.yaml -f deploy/kubernetes/rayjob.yaml
apiVersion: ray.io/v1
kind: RayJob
metadata:
  name: emcluster-atari12
spec:
  clusterSelector:
    ray.io/cluster: emcluster
  submissionMode: K8sJobMode
  # The driver runs on the head and joins the cluster it runs in; the run directory is on the shared volume.
  entrypoint: >-
    emcluster train configs/atari12.yaml --address auto --run-dir /runs/atari12-seed0
  activeDeadlineSeconds: 1209600      # two weeks; a timed-out job continues with --resume
  backoffLimit: 0                     # a failed driver is resumed by hand (--resume), not rerun from scratch
  submitterPodTemplate:
    spec:
      restartPolicy: Never
      containers:
        - name: ray-job-submitter
          image: ghcr.io/emcluster-dist/emcluster_dist:0.1.0-ray2.61.0-py311-gpu
          env:
            - name: RAY_AUTH_MODE
              value: token
            - name: RAY_AUTH_TOKEN
              valueFrom:
                secretKeyRef:
                  name: emcluster-ray-token
                  key: token
