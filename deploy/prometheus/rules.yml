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
          summary: "run {{ $labels.run }}: no EM iteration in 3 h"
      - alert: EmclusterRunVanished
        # A run whose series were scraped in the past hour and are gone now, at an iteration short of
        # the em.iterations it was to complete: its driver died (a kill, a lost node, OOM) or was
        # stopped. A run that finishes leaves at its last iteration and does not fire; a resumed run
        # exports again and the alert ends.
        expr: |
          max by (run, config) (max_over_time(ray_emcluster_iteration[1h]))
            < max by (run, config) (max_over_time(ray_emcluster_planned_iterations[1h]))
          unless on (run) ray_emcluster_iteration
        for: 2m
        labels: {severity: warning}
        annotations:
          summary: "run {{ $labels.run }} ({{ $labels.config }}): its series are gone at iteration {{ $value }}, before its last"
      - alert: EmclusterActorFailures
        # Each failure spends one of faults.max_failures; one more than that stops the run.
        expr: sum by (run, config, actor) (increase(ray_emcluster_actor_failures_total[15m])) > 0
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
      - alert: EmclusterLearnerStalled
        # A learner's running M-step has made no progress (env steps, collector rounds, updates) for
        # 5 min, as the driver's M-step watch reports it. At faults.m_step_stall_s (600 s by default)
        # the run replaces the learner itself; this says so first, and keeps firing while the
        # replacement hangs too. The gauge is the watch's: a run with the watch off
        # (m_step_stall_s: null) exports none, so this cannot fire for it (EmclusterNoProgress does).
        expr: max by (run, config, policy) (ray_emcluster_learner_stalled_seconds) > 300
        for: 1m
        labels: {severity: warning}
        annotations:
          summary: "run {{ $labels.run }}, policy {{ $labels.policy }}: its M-step has made no progress for {{ $value }} s"
      - alert: EmclusterEvaluationSlow
        # The last E-step took over 4 times the run's median E-step of the past 6 hours: evaluators
        # lost (fewer left than the run started with), starved or hung until their timeout.
        expr: max by (run, config) (ray_emcluster_e_step_seconds) > 4 * max by (run, config) (quantile_over_time(0.5, ray_emcluster_e_step_seconds[6h]))
        for: 10m
        labels: {severity: warning}
        annotations:
          summary: "run {{ $labels.run }}: the last E-step took {{ $value }} s, over 4 times its median of 6 h"
      - alert: RayNodeGone
        # Fewer Ray metrics endpoints answer than did at any time in the past hour: a node left (a
        # preempted worker) or stopped answering.
        expr: count(up{job="ray"} == 1) < max_over_time(count(up{job="ray"} == 1)[1h:1m])
        for: 2m
        labels: {severity: warning}
        annotations:
          summary: "{{ $value }} Ray nodes answer, fewer than in the past hour"
      - alert: RayMetricsEndpointDown
        expr: up{job=~"ray.*"} == 0
        for: 5m
        labels: {severity: critical}
        annotations:
          summary: "{{ $labels.job }} target {{ $labels.instance }} is not answering (node down, or a wrong token)"
