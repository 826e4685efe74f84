"""The deployment files parse and keep the rules: loopback-only published ports, token auth on
and never disabled, no token in the image, one pinned image for all Ray nodes, /dev/shm sized,
GPUs on the learner group, Prometheus and Grafana wired to this system's metrics."""
import json
import re
import subprocess

import pytest
import yaml

from conftest import ROOT

RAY_VERSION = "2.61.0"
DEPLOY = ROOT / "deploy"


def load_all(path):
    return [d for d in yaml.safe_load_all(path.read_text()) if d is not None]


@pytest.fixture(scope="module")
def compose():
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def ray_services(compose):
    return {name: s for name, s in compose["services"].items() if "ray start" in str(s.get("command", ""))}


def test_compose_has_a_head_scalable_workers_tensorboard_prometheus_and_grafana(compose):
    services = compose["services"]
    assert {"ray-head", "ray-worker", "tensorboard", "prometheus", "grafana"} <= set(services)
    assert "--head" in services["ray-head"]["command"]
    assert "--address=ray-head:6379" in services["ray-worker"]["command"]
    assert "ports" not in services["ray-worker"]          # workers scale: nothing published, no port clash
    assert "/runs" in services["tensorboard"]["command"] and any("/runs" in v for v in services["tensorboard"]["volumes"])


def test_compose_publishes_ports_on_loopback_only(compose):
    published = 0
    for name, service in compose["services"].items():
        for port in service.get("ports", []):
            published += 1
            assert isinstance(port, str) and port.startswith("127.0.0.1:"), f"{name}: {port!r} is not loopback-only"
    assert published >= 4
    head_ports = [p.split(":")[1] for p in compose["services"]["ray-head"]["ports"]]
    assert "6379" not in head_ports and "10001" not in head_ports     # GCS and client stay on the compose network


def test_every_ray_node_runs_with_token_auth_from_a_secret_and_the_same_pinned_image(compose):
    nodes = ray_services(compose)
    assert set(nodes) == {"ray-head", "ray-worker"}
    images = {s["image"] for s in nodes.values()}
    assert len(images) == 1
    (image,) = images
    assert image.split(":")[1] != "latest" and f"ray{RAY_VERSION}" in image
    for name, s in nodes.items():
        env = s["environment"]
        assert env["RAY_AUTH_MODE"] == "token", name
        assert env["RAY_AUTH_TOKEN_PATH"].startswith("/run/secrets/") and "ray_token" in s["secrets"], name
        assert "RAY_AUTH_TOKEN" not in env, f"{name}: a token value in the compose file"
        assert s["shm_size"], name
        assert re.search(r"--num-cpus=", s["command"]), f"{name}: Ray would read the host's CPU count"
    assert compose["secrets"]["ray_token"]["file"].startswith("./deploy/secrets/")
    for path in [ROOT / "docker-compose.yml", ROOT / "Dockerfile", *DEPLOY.rglob("*.y*ml")]:
        assert "RAY_AUTH_MODE=disabled" not in path.read_text() and "RAY_AUTH_MODE: disabled" not in path.read_text()


def test_the_dockerfile_pins_ray_and_python_and_bakes_no_token():
    text = (ROOT / "Dockerfile").read_text()
    assert f"ARG RAY_VERSION={RAY_VERSION}" in text and "ARG PYTHON_TAG=py311" in text
    assert "FROM rayproject/ray:${RAY_VERSION}-${PYTHON_TAG}-${VARIANT}" in text
    assert "ARG VARIANT=cpu" in text                               # CUDA by --build-arg VARIANT=gpu
    assert "-c constraints-dev.txt" in text
    assert "RAY_AUTH_MODE=token" in text
    assert not re.search(r"RAY_AUTH_TOKEN[^_]", text) and "auth_token" not in text
    ignored = (ROOT / ".dockerignore").read_text().split()
    assert "deploy/secrets" in ignored and ".venv" in ignored
    constraints = (ROOT / "constraints-dev.txt").read_text()
    assert f"ray=={RAY_VERSION}" in constraints or f"ray[default]=={RAY_VERSION}" in constraints


def test_no_secret_is_committed():
    tracked = subprocess.run(["git", "ls-files", "deploy/secrets"], cwd=ROOT, capture_output=True,
                             text=True).stdout.split()
    assert tracked in ([], ["deploy/secrets/README.md"]), tracked


def test_kuberay_cluster_pins_one_image_keeps_auth_on_and_puts_gpus_on_the_learner_group():
    docs = load_all(DEPLOY / "kubernetes" / "raycluster.yaml")
    (cluster,) = [d for d in docs if d["kind"] == "RayCluster"]
    spec = cluster["spec"]
    assert spec["rayVersion"] == RAY_VERSION
    assert spec["headGroupSpec"]["serviceType"] == "ClusterIP"
    pods = [spec["headGroupSpec"]["template"]["spec"]] + [g["template"]["spec"] for g in spec["workerGroupSpecs"]]
    images = {c["image"] for pod in pods for c in pod["containers"]}
    assert len(images) == 1 and f"ray{RAY_VERSION}" in images.pop()
    for pod in pods:
        for c in pod["containers"]:
            env = {e["name"]: e for e in c["env"]}
            assert env["RAY_AUTH_MODE"]["value"] == "token"
            assert "secretKeyRef" in env["RAY_AUTH_TOKEN"]["valueFrom"]          # from a Secret, not a literal
            assert any(m["mountPath"] == "/dev/shm" for m in c["volumeMounts"])
            assert any(m["mountPath"] == "/runs" for m in c["volumeMounts"])
        assert any(v.get("emptyDir", {}).get("medium") == "Memory" for v in pod["volumes"])
    groups = {g["groupName"]: g for g in spec["workerGroupSpecs"]}
    assert set(groups) == {"cpu-workers", "gpu-workers"}
    gpu = groups["gpu-workers"]
    limits = gpu["template"]["spec"]["containers"][0]["resources"]["limits"]
    assert int(limits["nvidia.com/gpu"]) >= 1 and gpu["rayStartParams"]["num-gpus"] == limits["nvidia.com/gpu"]
    cpu_limits = groups["cpu-workers"]["template"]["spec"]["containers"][0]["resources"]["limits"]
    assert "nvidia.com/gpu" not in cpu_limits
    assert spec["headGroupSpec"]["rayStartParams"]["num-cpus"] == "0"         # no actor on the driver's node
    (pvc,) = [d for d in docs if d["kind"] == "PersistentVolumeClaim"]
    assert "ReadWriteMany" in pvc["spec"]["accessModes"]


def test_the_rayjob_runs_the_atari12_config_on_that_cluster():
    (job,) = load_all(DEPLOY / "kubernetes" / "rayjob.yaml")
    assert job["kind"] == "RayJob"
    assert job["spec"]["clusterSelector"]["ray.io/cluster"] == "emcluster"
    entry = job["spec"]["entrypoint"]
    assert entry.startswith("emcluster train configs/atari12.yaml") and "--address auto" in entry
    assert "--run-dir /runs/" in entry
    assert (ROOT / "configs" / "atari12.yaml").exists()


def test_the_cluster_launcher_config_pins_the_image_and_turns_auth_on():
    cfg = yaml.safe_load((DEPLOY / "cluster.yaml").read_text())
    assert cfg["provider"]["type"] == "aws"
    assert f"ray{RAY_VERSION}" in cfg["docker"]["image"]
    options = " ".join(cfg["docker"]["run_options"])
    assert "RAY_AUTH_MODE=token" in options and "--shm-size" in options
    assert cfg["head_node_type"] in cfg["available_node_types"]
    assert any("--dashboard-host=127.0.0.1" in c for c in cfg["head_start_ray_commands"])


def test_prometheus_scrapes_every_ray_node_with_the_token_and_grafana_reads_it():
    prom = yaml.safe_load((DEPLOY / "prometheus" / "prometheus.yml").read_text())
    (job,) = prom["scrape_configs"]
    assert job["authorization"]["credentials_file"] == "/run/secrets/ray_token"
    assert job["static_configs"][0]["targets"] == ["ray-head:8080"]
    assert job["dns_sd_configs"][0]["names"] == ["ray-worker"] and job["dns_sd_configs"][0]["port"] == 8080
    datasource = yaml.safe_load((DEPLOY / "grafana" / "provisioning" / "datasources" / "prometheus.yml").read_text())
    assert datasource["datasources"][0]["url"] == "http://prometheus:9090"
    dash = json.loads((DEPLOY / "grafana" / "dashboards" / "emcluster.json").read_text())
    exprs = " ".join(t["expr"] for p in dash["panels"] for t in p["targets"])
    from emcluster_dist.runtime.metrics import RayMetrics  # noqa: F401  (the names below are its metrics)
    names = set(re.findall(r"ray_(emcluster_[a-z_]+)", exprs))
    assert names >= {"emcluster_env_steps", "emcluster_env_steps_per_second", "emcluster_replay_size",
                     "emcluster_e_step_seconds", "emcluster_m_step_seconds", "emcluster_task_return",
                     "emcluster_actor_failures_total", "emcluster_actor_restarts_total"}
    source = (ROOT / "emcluster_dist" / "runtime" / "metrics.py").read_text()
    for name in names:
        assert f'"{name.removesuffix("_total")}"' in source, f"the dashboard reads {name}, which is never recorded"
