# The paper's Atari job (the built-in config atari12) as a KubeRay RayJob on the RayCluster of
# raycluster.yaml (clusterSelector: the cluster stays up after the job, so a --resume can follow).
# kubectl apply -f deploy/kubernetes/raycluster.yaml -f deploy/kubernetes/rayjob.yaml
# The submitter gets the cluster's token from KubeRay (the RayCluster's authOptions), not from here.
apiVersion: ray.io/v1
kind: RayJob
metadata:
  name: emcluster-atari12
spec:
  clusterSelector:
    ray.io/cluster: emcluster
  submissionMode: K8sJobMode
  # The driver runs on the head and joins the cluster it runs in; the run directory is on the shared volume.
  # --resume-if-present: the first submission starts the run, a resubmission (or a retry) continues it
  # from its last checkpoint, and one after it finished exits 0 at once: the manifest never changes
  entrypoint: >-
    emcluster train atari12 --address auto --run-dir /runs/atari12-seed0 --resume-if-present
  activeDeadlineSeconds: 1209600      # two weeks; a timed-out job continues when submitted again
  backoffLimit: 2                     # a failed driver is retried: it resumes (--resume-if-present)
  submitterPodTemplate:
    metadata:
      labels:
        app.kubernetes.io/name: emcluster-dist
        app.kubernetes.io/component: emcluster-job-submitter     # let in by the NetworkPolicy
    spec:
      restartPolicy: Never
      automountServiceAccountToken: false      # it only talks to the head's Jobs API
      securityContext:
        runAsNonRoot: true
        runAsUser: 1000
        runAsGroup: 100
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: ray-job-submitter
          image: registry.example.com/your-org/emcluster_dist:0.1.0-ray2.61.0-py311-gpu
          securityContext:
            allowPrivilegeEscalation: false
            capabilities: {drop: [ALL]}
