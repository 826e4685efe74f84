"""The placement plan from node sizes alone (no Ray started): every actor with what it asks for and
where it goes, and a GPU ask larger than the largest node refused though the cluster has enough."""

import pytest

from emcluster_dist import config as C
from emcluster_dist.config import RuntimeConfig

from conftest import CONFIGS



def test_a_gpu_ask_larger_than_the_largest_node_is_refused_though_the_cluster_has_enough(monkeypatch):
    """Two nodes of one GPU each: 2 GPUs in all, but no actor can get 2 on one node (Ray would leave it
    pending forever). The cluster's figures are Ray's, as a two-node GPU cluster reports them."""
    import ray

    from emcluster_dist.runtime.cluster import ClusterError
    from emcluster_dist.runtime.placement import check_gpus

    monkeypatch.setattr(ray, "cluster_resources", lambda: {"CPU": 16.0, "GPU": 2.0})
    monkeypatch.setattr(ray, "nodes", lambda: [{"Alive": True, "Resources": {"CPU": 8.0, "GPU": 1.0}},
                                               {"Alive": True, "Resources": {"CPU": 8.0, "GPU": 1.0}},
                                               {"Alive": False, "Resources": {"CPU": 8.0, "GPU": 4.0}}])
    with pytest.raises(ClusterError, match=r"^runtime.learner_gpus: one of the learners asks for 2 GPUs; "
                                           r"the largest node has 1$"):
        check_gpus(RuntimeConfig(learner_gpus=2.0), 1)
    with pytest.raises(ClusterError, match=r"runtime.collector_gpus: one of the collectors asks for 2 GPUs"):
        check_gpus(RuntimeConfig(collectors=1, collector_gpus=2.0), 1)
    check_gpus(RuntimeConfig(learner_gpus=1.0), 2)                 # one per node fits
    check_gpus(RuntimeConfig(learner_gpus=0.5), 4)


def test_the_placement_plan_lists_every_actor_with_what_it_asks_and_where_it_goes():
    from emcluster_dist.runtime import placement

    cfg = C.load(CONFIGS / "atari_smoke.yaml", ["runtime.collectors=2", "runtime.evaluators=3"])
    plan = placement.layout(cfg, 2, 0.25, 0.5, 0.125)
    assert plan.counts == {"learner": 2, "replay": 2, "collector": 4, "evaluator": 3} and plan.actors == 11
    assert placement.actor_count(cfg, 2) == 11
    assert plan.slot("replay").options() == {"num_cpus": 0.25, "num_gpus": 0.0}            # a learner's share
    assert plan.slot("evaluator").options() == {"num_cpus": 0.5, "num_gpus": 0.0, "scheduling_strategy": "SPREAD"}
    assert plan.slot("collector").options()["scheduling_strategy"] == "SPREAD"
    assert plan.describe() == "2 learners, 3 evaluators, 4 collectors"
    tabular = placement.layout(C.load(CONFIGS / "corner_grid.yaml"), 4, 0.2, 0.2, 0.2)
    assert tabular.counts["replay"] == 0 and tabular.actors == 6                           # no replay actors
    # the replay's memory: asked by the replay actor beside its learner, or by a learner holding its replay
    mib = 2**20
    node = [{"CPU": 2.0, "GPU": 0.0, "memory": 50.0 * mib}]
    for actor, asker in (("true", "replay"), ("false", "learner")):
        cfg = C.load(CONFIGS / "pendulum.yaml", [f"replay.actor={actor}"])
        need = placement.replay_bytes(cfg)
        assert need == 1_000_000 * 70                                  # 1e6 rows of 70 bytes
        plan = placement.layout(cfg, 4, 0.2, 0.2, 0.2, replay_memory=need)
        assert plan.slot(asker).options()["memory"] == need and plan.grouped == (actor == "true")
        why = placement.group_misfit(plan, node)
        assert why is not None and "(its replay 0.0652 GiB); no node has that (1 node: 2 CPU, 0.0488 GiB memory)" in why
        assert placement.group_misfit(plan, [{**node[0], "memory": 100.0 * mib}]) is None
    assert placement.group_misfit(tabular, node) is None


def test_a_sweeps_slice_below_the_cpu_floor_is_refused_naming_the_share():
    """A config's own share below 0.02 is refused at load; a sweep's slice of the cluster (shares set
    after loading) meets the same floor where the CPUs are planned."""
    from dataclasses import replace

    from emcluster_dist.config import ConfigError
    from emcluster_dist.runtime.placement import plan_cpus

    rc = replace(RuntimeConfig(), learner_cpus=0.01, evaluator_cpus=0.01, collector_cpus=0.01)
    with pytest.raises(ConfigError, match=r"runtime.learner_cpus: 0.01 CPU per actor, below 0.02: fewer runs"):
        plan_cpus(rc, 4, total=2.0)
    assert plan_cpus(replace(RuntimeConfig(), learner_cpus=0.25, evaluator_cpus=0.25), 4, total=2.0)[:2] == (0.25, 0.25)


def test_bench_plan_places_the_policy_groups_on_the_shipped_rayclusters_nodes_and_says_what_to_change(
        tmp_path, capfd):
    """`bench plan CONFIG --cluster MANIFEST`: the nodes a RayCluster starts (replicas, CPUs and GPUs
    from rayStartParams, Ray's memory 70% of the pod's limit), where each policy group lands (only
    where all it asks for is free), and, where one fits no node, the change that makes room."""
    from conftest import ROOT, cli

    from emcluster_dist.bench.plan import cluster_nodes, quantity

    assert [quantity(q) for q in ("16", "500m", "64Gi", "1.5G")] == [16, 0.5, 64 * 2**30, 1.5e9]
    shipped = ROOT / "deploy" / "kubernetes" / "raycluster.yaml"
    nodes = cluster_nodes(str(shipped))
    assert [n for n, _ in nodes] == ["head", *(f"cpu-workers-{i}" for i in range(6)), "gpu-workers-0", "gpu-workers-1"]
    assert nodes[-1][1] == {"CPU": 16.0, "GPU": 1.0, "memory": 0.7 * 120 * 2**30} and nodes[0][1]["CPU"] == 0
    from conftest import one_error_line

    assert "bench plan --cluster /nonexistent.yaml: " in one_error_line(
        cli(capfd, "bench", "plan", "atari12", "--cluster", "/nonexistent.yaml"))
    assert "no RayCluster (or RayJob rayClusterSpec) in it" in one_error_line(
        cli(capfd, "bench", "plan", "atari12", "--cluster", ROOT / "deploy" / "prometheus" / "rules.yml"))
    from emcluster_dist.bench.plan import on_cluster
    from emcluster_dist.runner import load_config

    cfg, task_set = load_config("atari12", [])
    capfd.readouterr()
    assert on_cluster(cfg, task_set, str(shipped)) == 0
    out = capfd.readouterr().out
    assert "  gpu-workers-0    policies 0, 1, 2: 71.9 of 84.0 GiB" in out
    assert "  gpu-workers-1    policy 3: 24.0 of 84.0 GiB" in out and "the plan fits" in out
    one = tmp_path / "one_gpu.yaml"                 # the manifest as it was: one GPU worker
    one.write_text(shipped.read_text().replace("      replicas: 2\n      minReplicas: 2\n",
                                                "      replicas: 1\n      minReplicas: 1\n"))
    assert on_cluster(cfg, task_set, str(one)) == 1
    assert ("policy 3 fits no node left: Ray would wait for room that never comes (the autoscaler is what adds "
            "nodes). Change: 1 more node of gpu-workers (each holds 3): raise its replicas") in capfd.readouterr().out
