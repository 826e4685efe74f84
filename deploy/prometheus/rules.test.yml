# promtool unit tests of rules.yml (`promtool test rules deploy/prometheus/rules.test.yml`; the suite
# runs them, tests/unit/test_promtool.py): every alert fires on a series that should trip it and stays
# silent on a healthy one.
rule_files:
  - rules.yml
evaluation_interval: 1m

tests:
  - name: no iteration for 3 h fires; an iteration every 10 min does not
    interval: 1m
    input_series:
      - series: 'ray_emcluster_iteration{run="stuck"}'
        values: '1x9 2x9 3x300'
      - series: 'ray_emcluster_iteration{run="healthy"}'
        values: '1x9 2x9 3x9 4x9 5x9 6x9 7x9 8x9 9x9 10x9 11x9 12x9 13x9 14x9 15x9 16x9 17x9 18x9 19x9 20x9 21x9 22x9 23x9 24x9 25x9 26x9'
    alert_rule_test:
      - eval_time: 190m
        alertname: EmclusterNoProgress
        exp_alerts: []
      - eval_time: 230m
        alertname: EmclusterNoProgress
        exp_alerts:
          - exp_labels: {severity: warning, run: stuck}
            exp_annotations: {summary: "run stuck: no EM iteration in 3 h"}

  - name: a failure fires; none does not
    interval: 1m
    input_series:
      - series: 'ray_emcluster_actor_failures_total{run="hurt", actor="learner"}'
        values: '0 0 0 1 1 1'
      - series: 'ray_emcluster_actor_failures_total{run="healthy", actor="learner"}'
        values: '0 0 0 0 0 0'
    alert_rule_test:
      - eval_time: 5m
        alertname: EmclusterActorFailures
        exp_alerts:
          - exp_labels: {severity: warning, run: hurt, actor: learner}
            exp_annotations: {summary: "run hurt: 1 learner failure(s) in 15 min"}

  - name: an M-step of 0 env steps/s for 30 min fires; a moving one does not
    interval: 1m
    input_series:
      - series: 'ray_emcluster_env_steps_per_second{run="stuck", policy="1"}'
        values: '0x40'
      - series: 'ray_emcluster_env_steps_per_second{run="healthy", policy="1"}'
        values: '100x40'
    alert_rule_test:
      - eval_time: 35m
        alertname: EmclusterStepsStalled
        exp_alerts:
          - exp_labels: {severity: warning, run: stuck, policy: "1"}
            exp_annotations: {summary: "run stuck, policy 1: 0 env steps/s in its last M-step"}

  - name: a learner without progress for over 5 min fires; one whose progress grows does not
    interval: 1m
    input_series:
      - series: 'ray_emcluster_learner_stalled_seconds{run="stuck", policy="0"}'
        values: '0+60x10'
      - series: 'ray_emcluster_learner_stalled_seconds{run="healthy", policy="0"}'
        values: '0 30 0 30 0 30 0 30 0 30 0'
    alert_rule_test:
      - eval_time: 7m
        alertname: EmclusterLearnerStalled
        exp_alerts:
          - exp_labels: {severity: warning, run: stuck, policy: "0"}
            exp_annotations: {summary: "run stuck, policy 0: its M-step has made no progress for 420 s"}
      - eval_time: 5m
        alertname: EmclusterLearnerStalled
        exp_alerts: []

  - name: an E-step 10 times the median fires; steady E-steps do not
    interval: 1m
    input_series:
      - series: 'ray_emcluster_e_step_seconds{run="slow"}'
        values: '60x400 600x20'
      - series: 'ray_emcluster_e_step_seconds{run="healthy"}'
        values: '60x420'
    alert_rule_test:
      - eval_time: 415m
        alertname: EmclusterEvaluationSlow
        exp_alerts:
          - exp_labels: {severity: warning, run: slow}
            exp_annotations: {summary: "run slow: the last E-step took 600 s, over 4 times its median of 6 h"}

  - name: a node whose endpoint goes fires; all nodes answering do not
    interval: 1m
    input_series:
      - series: 'up{job="ray", instance="head:8080"}'
        values: '1x80'
      - series: 'up{job="ray", instance="worker:8080"}'
        values: '1x60 0x20'
    alert_rule_test:
      - eval_time: 59m
        alertname: RayNodeGone
        exp_alerts: []
      - eval_time: 70m
        alertname: RayNodeGone
        exp_alerts:
          - exp_labels: {severity: warning}
            exp_annotations: {summary: "1 Ray nodes answer, fewer than in the past hour"}

  - name: an endpoint down for 5 min fires; an answering one does not
    interval: 1m
    input_series:
      - series: 'up{job="ray", instance="worker:8080"}'
        values: '1 1 0x10'
      - series: 'up{job="ray", instance="head:8080"}'
        values: '1x12'
    alert_rule_test:
      - eval_time: 9m
        alertname: RayMetricsEndpointDown
        exp_alerts:
          - exp_labels: {severity: critical, job: ray, instance: "worker:8080"}
            exp_annotations: {summary: "ray target worker:8080 is not answering (node down, or a wrong token)"}

  - name: a run whose series vanish short of its planned iterations fires; one that finished does not
    interval: 1m
    input_series:
      # died after iteration 3 of 10 (its series end at 5m: gone from queries 5 min later, the
      # lookback, and the alert fires 2 min after that); finished at 10 of 10 (its series end too)
      - series: 'ray_emcluster_iteration{run="dead-1a2b3c", config="grid"}'
        values: '1 2 3 3 3 3'
      - series: 'ray_emcluster_planned_iterations{run="dead-1a2b3c", config="grid"}'
        values: '10x5'
      - series: 'ray_emcluster_iteration{run="done-4d5e6f", config="grid"}'
        values: '7 8 9 10 10 10'
      - series: 'ray_emcluster_planned_iterations{run="done-4d5e6f", config="grid"}'
        values: '10x5'
      # still running at iteration 2 of 10
      - series: 'ray_emcluster_iteration{run="alive-7a8b9c", config="grid"}'
        values: '1+0.1x20'
      - series: 'ray_emcluster_planned_iterations{run="alive-7a8b9c", config="grid"}'
        values: '10x20'
    alert_rule_test:
      - eval_time: 4m
        alertname: EmclusterRunVanished
        exp_alerts: []
      - eval_time: 20m
        alertname: EmclusterRunVanished
        exp_alerts:
          - exp_labels: {severity: warning, run: dead-1a2b3c, config: grid}
            exp_annotations: {summary: "run dead-1a2b3c (grid): its series are gone at iteration 3, before its last"}
