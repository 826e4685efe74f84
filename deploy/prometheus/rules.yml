# Alert rules for an emcluster run (loaded by prometheus.yml; the metric names are docs/metrics.md's).
# The thresholds suit the shipped Atari configs (an EM iteration of atari12 takes well under 3 h on
# the RayCluster of deploy/kubernetes); tune `for:` and the windows to your task set.
groups:
  - name: emcluster
    rules:
      - alert: EmclusterNoProgress
        # No E-step in 3 hours on a run that exported one before: a hung or starved run.
        expr: changes(ray_emcluster_iteration[3h]) == 0 and ray_emcluster_iteration > 0
        for: 15m
        labels: {severity: warning}
        annotations:
          summary: "run {{ $labels.run }}: no EM iteration in 3 h (last {{ $value }})"
      - alert: EmclusterActorFailures
        # Each failure spends one of faults.max_failures; one more than that stops the run.
        expr: sum by (run, actor) (increase(ray_emcluster_actor_failures_total[15m])) > 0
        labels: {severity: warning}
        annotations:
          summary: "run {{ $labels.run }}: {{ $value }} {{ $labels.actor }} failure(s) in 15 min"
      - alert: EmclusterStepsStalled
        # A policy whose last M-step made no env steps per second.
        expr: ray_emcluster_env_steps_per_second == 0
        for: 30m
        labels: {severity: warning}
        annotations:
          summary: "run {{ $labels.run }}, policy {{ $labels.policy }}: 0 env steps/s in its last M-step"
      - alert: RayMetricsEndpointDown
        expr: up{job=~"ray.*"} == 0
        for: 5m
        labels: {severity: critical}
        annotations:
          summary: "{{ $labels.job }} target {{ $labels.instance }} is not answering (node down, or a wrong token)"
