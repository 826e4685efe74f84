"""The deployment files parse and keep the rules: loopback-only published ports, token auth on
and never disabled (KubeRay's authOptions, `ray up`'s own token shipping), no token in the image,
one pinned image for all Ray nodes built once, /dev/shm sized, /runs writable by the ray user,
no privilege escalation in any container, health-gated start-up, GPUs on the learner group,
Prometheus, its alert rules and Grafana on the metric names really exported. The schemas of the
tools themselves are checked by ../shared/tools/deploy-check (.ci/run)."""

import json
import re
import subprocess

import pytest
import yaml

from conftest import ROOT, exported_names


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


def test_the_dockerfile_pins_ray_and_python_installs_the_lock_and_bakes_no_token():
    text = (ROOT / "Dockerfile").read_text()
    assert f"ARG RAY_VERSION={RAY_VERSION}" in text and "ARG PYTHON_TAG=py311" in text
    assert "FROM rayproject/ray:${RAY_VERSION}-${PYTHON_TAG}-${VARIANT}" in text
    assert "ARG VARIANT=cpu" in text                               # CUDA by --build-arg VARIANT=gpu
    assert "-r requirements/base.lock" in text and "python requirements/verify.py requirements/base.lock" in text
    assert "pip install --no-cache-dir --no-deps ." in text        # the project on top of the lock, nothing else
    assert "RAY_AUTH_MODE=token" in text
    assert not re.search(r"RAY_AUTH_TOKEN[^_]", text) and "auth_token" not in text
    ignored = (ROOT / ".dockerignore").read_text().split()
    assert "deploy/secrets" in ignored and ".venv" in ignored
    base = (ROOT / "requirements" / "base.lock").read_text()
    assert re.search(rf"\nray=={re.escape(RAY_VERSION)}[ \n]", base)


def test_the_image_takes_sudo_away_and_gives_runs_to_the_ray_user():
    text = (ROOT / "Dockerfile").read_text()
    root_part = text[text.index("USER root"):text.index("USER ray")]
    assert "/etc/sudoers.d/*" in root_part and "/etc/sudoers" in root_part       # no passwordless sudo left
    assert "! su ray -s /bin/sh -c 'sudo -n true'" in root_part            # and the build proves it
    assert "mkdir -p /runs" in root_part and "chown ray:users /runs" in root_part
    assert text.rstrip().splitlines()[-1].strip().startswith("RAY_USAGE_STATS_ENABLED")  # ENV block is last
    assert text.index("USER ray") > text.index("USER root") and "USER root" not in text[text.index("USER ray"):]
    assert "VOLUME /runs" in text


def test_no_secret_is_committed():
    tracked = subprocess.run(["git", "ls-files", "deploy/secrets"], cwd=ROOT, capture_output=True,
                             text=True).stdout.split()
    assert tracked in ([], ["deploy/secrets/README.md"]), tracked


def kuberay_pods():
    docs = load_all(DEPLOY / "kubernetes" / "raycluster.yaml")
    (cluster,) = [d for d in docs if d["kind"] == "RayCluster"]
    spec = cluster["spec"]
    pods = [spec["headGroupSpec"]["template"]["spec"]] + [g["template"]["spec"] for g in spec["workerGroupSpecs"]]
    (job,) = load_all(DEPLOY / "kubernetes" / "rayjob.yaml")
    return docs, spec, pods, job["spec"]["submitterPodTemplate"]["spec"]


def test_kuberay_cluster_pins_one_image_uses_auth_options_and_puts_gpus_on_the_learner_group():
    docs, spec, pods, submitter = kuberay_pods()
    assert spec["rayVersion"] == RAY_VERSION
    assert spec["headGroupSpec"]["serviceType"] == "ClusterIP"
    images = {c["image"] for pod in pods + [submitter] for c in pod["containers"]}
    assert len(images) == 1 and f"ray{RAY_VERSION}" in images.pop()
    # Token auth through KubeRay itself: it wires the token into every Ray container, the submitter
    # and its own dashboard client; nothing is wired by hand, which its dashboard client would miss.
    assert spec["authOptions"] == {"mode": "token", "secretName": "emcluster-ray-token"}
    text = (DEPLOY / "kubernetes" / "raycluster.yaml").read_text()
    assert "--from-file=auth_token=" in text and "--from-literal" not in text    # KubeRay's key; no token in `ps`
    for pod in pods + [submitter]:
        for c in pod["containers"]:
            names = {e["name"] for e in c.get("env", [])}
            assert not names & {"RAY_AUTH_TOKEN", "RAY_AUTH_MODE", "RAY_AUTH_TOKEN_PATH"}, c["name"]
    for pod in pods:
        for c in pod["containers"]:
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


def test_no_kubernetes_container_can_escalate_and_runs_is_the_ray_users():
    _, _, pods, submitter = kuberay_pods()
    for pod in pods + [submitter]:
        sc = pod["securityContext"]
        assert sc["runAsNonRoot"] is True and sc["runAsUser"] == 1000, sc
        assert sc["seccompProfile"] == {"type": "RuntimeDefault"}
        for c in pod["containers"]:
            csc = c["securityContext"]
            assert csc["allowPrivilegeEscalation"] is False and csc["capabilities"]["drop"] == ["ALL"], c["name"]
    for pod in pods:                                        # the volume at /runs is group-writable for ray
        assert pod["securityContext"]["fsGroup"] == 100


def test_the_runs_claim_names_its_storage_class_and_a_network_policy_guards_the_pods():
    docs, _, _, submitter = kuberay_pods()
    (pvc,) = [d for d in docs if d["kind"] == "PersistentVolumeClaim"]
    assert "ReadWriteMany" in pvc["spec"]["accessModes"] and pvc["spec"]["storageClassName"]
    text = (DEPLOY / "kubernetes" / "raycluster.yaml").read_text()
    assert "efs-sc" in text and "azurefile" in text and "filestore" in text      # RWX classes named for the reader
    (policy,) = [d for d in docs if d["kind"] == "NetworkPolicy"]
    spec = policy["spec"]
    assert spec["podSelector"] == {"matchLabels": {"ray.io/cluster": "emcluster"}}
    assert spec["policyTypes"] == ["Ingress", "Egress"]
    rules = spec["ingress"]
    assert rules[0] == {"from": [{"podSelector": {"matchLabels": {"ray.io/cluster": "emcluster"}}}]}
    outside = {p["port"] for rule in rules[1:] for p in rule["ports"]}
    assert outside == {8265, 8080}                         # Jobs API and metrics only; never 6379 or 10001
    for rule in rules[1:]:                                 # a peer from another namespace is pinned to its own
        for peer in rule["from"]:
            if "namespaceSelector" in peer:
                assert list(peer["namespaceSelector"]["matchLabels"]) == ["kubernetes.io/metadata.name"], peer
    out = spec["egress"]                                   # out: each other, and DNS in kube-system
    assert out[0] == {"to": [{"podSelector": {"matchLabels": {"ray.io/cluster": "emcluster"}}}]}
    assert out[1]["to"][0]["namespaceSelector"] == {"matchLabels": {"kubernetes.io/metadata.name": "kube-system"}}
    assert {p["port"] for p in out[1]["ports"]} == {53} and len(out) == 2
    for pod in [*kuberay_pods()[2], submitter]:            # no service-account token in any pod
        assert pod["automountServiceAccountToken"] is False
    (job,) = load_all(DEPLOY / "kubernetes" / "rayjob.yaml")
    labels = job["spec"]["submitterPodTemplate"]["metadata"]["labels"]
    assert {"podSelector": {"matchLabels": {"app.kubernetes.io/component":
                                           labels["app.kubernetes.io/component"]}}} in rules[1]["from"]


def test_the_rayjob_runs_the_atari12_config_on_that_cluster():
    (job,) = load_all(DEPLOY / "kubernetes" / "rayjob.yaml")
    assert job["kind"] == "RayJob"
    assert job["spec"]["clusterSelector"]["ray.io/cluster"] == "emcluster"
    entry = job["spec"]["entrypoint"]
    assert entry.startswith("emcluster train atari12 ") and "--address auto" in entry   # a built-in config
    assert "--run-dir /runs/" in entry
    # resubmitted or retried as it is, it continues the run there (and a finished one exits 0)
    assert entry.endswith(" --resume-if-present") and job["spec"]["backoffLimit"] >= 1
    assert (ROOT / "emcluster_dist" / "configs" / "atari12.yaml").exists()


def test_the_cluster_launcher_lets_ray_ship_the_token_and_mounts_runs():
    cfg = yaml.safe_load((DEPLOY / "cluster.yaml").read_text())
    assert cfg["provider"]["type"] == "aws"
    assert f"ray{RAY_VERSION}" in cfg["docker"]["image"]
    assert cfg["auth_mode"] == "token"
    # `ray up` mounts the local token at ~/.ray/auth_token itself; a mount of ours there, under any
    # spelling of the path, would be a second mount of the same container path
    for target in cfg.get("file_mounts") or {}:
        assert not target.replace("/home/ray", "~").endswith(".ray/auth_token"), target
    options = " ".join(cfg["docker"]["run_options"])
    assert "RAY_AUTH_MODE=token" in options and "--shm-size" in options and "RAY_AUTH_TOKEN" not in options
    assert "-v /runs:/runs" in options and "no-new-privileges" in options
    init = " ".join(cfg["initialization_commands"])
    assert "mkdir -p /runs" in init and "chown 1000:100 /runs" in init
    assert cfg["head_node_type"] in cfg["available_node_types"]
    assert any("--dashboard-host=127.0.0.1" in c for c in cfg["head_start_ray_commands"])


def test_every_image_reference_is_one_placeholder_that_says_to_push_your_own():
    images = {yaml.safe_load((DEPLOY / "cluster.yaml").read_text())["docker"]["image"]}
    _, _, pods, submitter = kuberay_pods()
    images |= {c["image"] for pod in pods + [submitter] for c in pod["containers"]}
    assert len(images) == 1
    (image,) = images
    assert image.startswith("registry.example.com/your-org/"), image
    for path in [DEPLOY / "cluster.yaml", DEPLOY / "kubernetes" / "raycluster.yaml"]:
        assert "registry of your own" in path.read_text(), path


def test_prometheus_scrapes_every_ray_node_the_dashboard_and_the_autoscaler_with_the_token():
    prom = yaml.safe_load((DEPLOY / "prometheus" / "prometheus.yml").read_text())
    jobs = {j["job_name"]: j for j in prom["scrape_configs"]}
    assert set(jobs) == {"ray", "ray-dashboard", "ray-autoscaler"}
    for job in jobs.values():
        assert job["authorization"]["credentials_file"] == "/run/secrets/ray_token"
    assert jobs["ray"]["static_configs"][0]["targets"] == ["ray-head:8080"]
    dns = jobs["ray"]["dns_sd_configs"][0]
    assert dns["names"] == ["ray-worker"] and dns["port"] == 8080
    assert jobs["ray-dashboard"]["static_configs"][0]["targets"] == ["ray-head:44227"]
    assert jobs["ray-autoscaler"]["static_configs"][0]["targets"] == ["ray-head:44217"]
    assert prom["rule_files"] == ["/etc/prometheus/rules.yml"]
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    assert "./deploy/prometheus/rules.yml:/etc/prometheus/rules.yml:ro" in compose["services"]["prometheus"]["volumes"]


def test_the_dashboard_the_alert_rules_and_the_glossary_use_the_names_really_exported():
    exported = exported_names()
    datasource = yaml.safe_load((DEPLOY / "grafana" / "provisioning" / "datasources" / "prometheus.yml").read_text())
    assert datasource["datasources"][0]["url"] == "http://prometheus:9090"
    dash = json.loads((DEPLOY / "grafana" / "dashboards" / "emcluster.json").read_text())
    in_dashboard = set(re.findall(r"ray_emcluster_[a-z_]+", " ".join(t["expr"] for p in dash["panels"]
                                                                        for t in p["targets"])))
    assert in_dashboard == exported, in_dashboard ^ exported           # every metric plotted, none unknown
    rules = yaml.safe_load((DEPLOY / "prometheus" / "rules.yml").read_text())
    exprs = " ".join(r["expr"] for g in rules["groups"] for r in g["rules"])
    in_rules = set(re.findall(r"ray_emcluster_[a-z_]+", exprs))
    assert in_rules and in_rules <= exported, in_rules - exported
    glossary = (ROOT / "docs" / "metrics.md").read_text()
    in_docs = set(re.findall(r"`(ray_emcluster_[a-z_]+)`", glossary))
    assert in_docs == exported, in_docs ^ exported


def test_the_installed_exporter_adds_no_unit_to_ray_metric_names():
    """Ray records every metric with unit "1"; exporter 0.42b0 appended it (`..._env_steps_1`), which
    would leave the dashboard and the rules matching nothing. This is the installed exporter, fed as
    Ray feeds it."""
    from opentelemetry.exporter.prometheus import PrometheusMetricReader
    from opentelemetry.sdk.metrics import MeterProvider
    from prometheus_client import CollectorRegistry, generate_latest

    reader = PrometheusMetricReader()
    provider = MeterProvider(metric_readers=[reader])
    try:
        meter = provider.get_meter("emcluster-test")
        meter.create_gauge("ray_emcluster_env_steps", unit="1").set(5, {"policy": "0"})
        meter.create_counter("ray_emcluster_actor_failures", unit="1").add(1, {"actor": "learner"})
        registry = CollectorRegistry()
        registry.register(reader._collector)
        names = {line.split("{")[0].split(" ")[0] for line in generate_latest(registry).decode().splitlines()
                 if line.startswith("ray_")}
    finally:
        provider.shutdown()
    assert names == {"ray_emcluster_env_steps", "ray_emcluster_actor_failures_total"}, names


def test_every_compose_service_is_hardened_and_the_image_is_built_once(compose):
    services = compose["services"]
    assert "name" not in compose                                    # Compose v1 refuses a top-level name
    for name, s in services.items():
        assert "no-new-privileges:true" in s.get("security_opt", []), name
        assert s.get("cap_drop") == ["ALL"], name
        assert s.get("privileged") is not True and s.get("user") not in ("root", "0"), name
    built = [name for name, s in services.items() if "build" in s]
    assert built == ["ray-head"]
    image = services["ray-head"]["image"]
    for name, s in services.items():
        if s.get("image") == image and name != "ray-head":
            assert s.get("pull_policy") == "never", f"{name} would look for the local image in a registry"


def test_compose_waits_for_a_healthy_head(compose):
    head = compose["services"]["ray-head"]
    test = " ".join(head["healthcheck"]["test"])
    assert "/api/gcs_healthz" in test and head["healthcheck"]["start_period"]
    for name in ("ray-worker", "tensorboard"):
        assert compose["services"][name]["depends_on"] == {"ray-head": {"condition": "service_healthy"}}, name
    text = (ROOT / "docker-compose.yml").read_text()
    assert "up -d --build --wait" in text and "up -d --build --wait" in (ROOT / "docs" / "deploying.md").read_text()


def test_secret_files_are_group_readable_only_by_the_services_that_read_them(compose):
    for name in ("ray-head", "ray-worker", "prometheus", "grafana"):
        assert compose["services"][name]["group_add"] == ["${SECRETS_GID:-2000}"], name
    for text in ((ROOT / "docker-compose.yml").read_text(), (ROOT / "SECURITY.md").read_text()):
        assert "chmod 640 deploy/secrets/*" in text and "chgrp" in text
