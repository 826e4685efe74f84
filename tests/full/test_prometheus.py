"""The monitoring stack against a real Prometheus (Debian's `prometheus` package: .ci/run installs it;
skipped where it is absent) scraping a real Ray head with the cluster token while a job runs on it:
every query of every Grafana panel returns series of the job's run, and the stalled-learner alert
fires on a hung learner."""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import urllib.parse
import urllib.request
from pathlib import Path

import pytest
import yaml

from conftest import ROOT, deadline_s, mounted_prometheus_config


PROMETHEUS, PROMTOOL = shutil.which("prometheus"), shutil.which("promtool")

needs_prometheus = pytest.mark.skipif(
    not (PROMETHEUS and PROMTOOL), reason="no prometheus/promtool binary (Debian's `prometheus` package; .ci/run "
                                          "installs it with apt-get)")

DEPLOY = ROOT / "deploy" / "prometheus"

DASHBOARD = ROOT / "deploy" / "grafana" / "dashboards" / "emcluster.json"

BIN = Path(sys.executable).parent





def panel_queries(run: str, rate_interval: str) -> list[tuple[str, str]]:
    """(panel title, expression) of every Grafana panel target, its variables substituted as Grafana
    would for one selected run."""
    board = json.loads(DASHBOARD.read_text())
    out = []
    for panel in board["panels"]:
        for target in panel.get("targets", []):
            expr = target["expr"].replace("$__rate_interval", rate_interval).replace("$run", re.escape(run))
            out.append((panel["title"], expr))
    return out


def query(port: int, expr: str) -> list[dict]:
    url = f"http://127.0.0.1:{port}/api/v1/query?" + urllib.parse.urlencode({"query": expr})
    with urllib.request.urlopen(url, timeout=5) as r:
        body = json.loads(r.read())
    assert body["status"] == "success", body
    return body["data"]["result"]


def firing(port: int, name: str) -> bool:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/v1/alerts", timeout=5) as r:
        alerts = json.loads(r.read())["data"]["alerts"]
    return any(a["labels"]["alertname"] == name and a["state"] == "firing" for a in alerts)


@needs_prometheus
@pytest.mark.ray
@pytest.mark.slow
def test_a_real_prometheus_scrapes_a_run_answers_every_panel_and_fires_the_stall_alert_on_a_hung_learner(tmp_path):
    import secrets

    from emcluster_dist import chaos, procs
    from test_cluster import free_ports, stop_cluster

    token = secrets.token_hex(16)
    token_file = tmp_path / "token"
    token_file.write_text(token)
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_ADDRESS")}
    env.update(RAY_AUTH_MODE="token", RAY_AUTH_TOKEN=token, RAY_USAGE_STATS_ENABLED="0",
               PATH=f"{BIN}:{env.get('PATH', '')}", PYTHONUNBUFFERED="1")
    temp_dir = __import__("tempfile").mkdtemp(prefix="rp", dir="/tmp")
    gcs, dash, metrics, prom, *agents = free_ports(7)
    scrape_s, eval_s = 1, 1
    # the shipped scrape config for the ray job, pointed at this head; the shipped rules, with the
    # stalled-learner alert's threshold and `for:` scaled to a two-minute job
    cfg = yaml.safe_load(mounted_prometheus_config(tmp_path, token_file).read_text())
    job = next(j for j in cfg["scrape_configs"] if j["job_name"] == "ray")
    job.pop("dns_sd_configs")
    job["static_configs"] = [{"targets": [f"127.0.0.1:{metrics}"], "labels": {"ray_node": "head"}}]
    cfg["scrape_configs"] = [job]
    cfg["global"] = {"scrape_interval": f"{scrape_s}s", "evaluation_interval": f"{eval_s}s"}
    rules = yaml.safe_load((DEPLOY / "rules.yml").read_text())
    stall = next(r for g in rules["groups"] for r in g["rules"] if r["alert"] == "EmclusterLearnerStalled")
    assert stall["expr"].endswith("> 300") and stall["for"] == "1m"
    threshold_s, for_s = 20, 5
    stall["expr"] = stall["expr"].replace("> 300", f"> {threshold_s}")
    stall["for"] = f"{for_s}s"
    (tmp_path / "rules.yml").write_text(yaml.safe_dump(rules))
    (tmp_path / "prometheus.yml").write_text(yaml.safe_dump(cfg))
    server = driver = None
    try:
        head = subprocess.run([str(BIN / "ray"), "start", "--head", f"--port={gcs}", "--node-ip-address=127.0.0.1",
                               "--num-cpus=2", f"--dashboard-port={dash}", "--dashboard-host=127.0.0.1",
                               f"--metrics-export-port={metrics}", f"--dashboard-agent-listen-port={agents[0]}",
                               f"--dashboard-agent-grpc-port={agents[1]}", f"--runtime-env-agent-port={agents[2]}",
                               f"--temp-dir={temp_dir}", "--disable-usage-stats"],
                              env=env, capture_output=True, text=True, timeout=120, cwd=tmp_path)
        assert head.returncode == 0, head.stdout[-2000:] + head.stderr[-2000:]
        server = subprocess.Popen([PROMETHEUS, f"--config.file={tmp_path / 'prometheus.yml'}",
                                   f"--storage.tsdb.path={tmp_path / 'tsdb'}",
                                   f"--web.listen-address=127.0.0.1:{prom}"],
                                  stdout=subprocess.DEVNULL, stderr=open(tmp_path / "prometheus.log", "w"))
        deadline = time.monotonic() + deadline_s(60)
        while True:                 # Prometheus answers once its storage and rules are loaded
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{prom}/-/ready", timeout=2) as r:
                    if r.status == 200:
                        break
            except OSError:
                pass
            assert time.monotonic() < deadline and server.poll() is None, (tmp_path / "prometheus.log").read_text()
            time.sleep(0.2)
        # a TD3 run with its replay actor (every panel has a series), a watch deadline long enough for
        # the alert to fire before the run replaces the hung learner
        run = "prom_job"
        driver = subprocess.Popen([sys.executable, "-m", "emcluster_dist", "train", "chaos_soak", "--address",
                                   f"127.0.0.1:{gcs}", "--run-dir", str(tmp_path / "run"),
                                   "--set", f"name={run}", "--set", "em.iterations=400",
                                   "--set", "faults.m_step_stall_s=60", "--set", "runtime.collectors=0",
                                   "--set", "runtime.collector_order=arrival"],
                                  env=env, cwd=ROOT, stdout=open(tmp_path / "driver.log", "w"),
                                  stderr=subprocess.STDOUT, start_new_session=True)
        deadline = time.monotonic() + deadline_s(180)
        while time.monotonic() < deadline and not query(prom, f'ray_emcluster_iteration{{run="{run}"}} >= 3'):
            assert driver.poll() is None, (tmp_path / "driver.log").read_text()[-3000:]
            time.sleep(1)
        assert query(prom, f'ray_emcluster_iteration{{run="{run}"}}'), "Prometheus never saw the run's iteration"
        # hang a learner inside its M-step: SIGSTOP, alive and silent
        raylet = next(p for p in procs.pids() if procs.program(p).endswith("/raylet") and temp_dir in procs.title(p))
        learners = chaos.actors_of(raylet)["learner"]
        assert learners, "no learner process under the head's raylet"
        while True:
            hot = chaos.busy(learners)
            if hot:
                break
        os.kill(hot[0], signal.SIGSTOP)
        hung = time.monotonic()
        crossed = fired = None
        while time.monotonic() - hung < deadline_s(120) and fired is None:
            if crossed is None and query(prom, f'ray_emcluster_learner_stalled_seconds{{run="{run}"}} > {threshold_s}'):
                crossed = time.monotonic()
            if firing(prom, "EmclusterLearnerStalled"):
                fired = time.monotonic()
            time.sleep(0.25)
        assert crossed is not None and fired is not None, (tmp_path / "driver.log").read_text()[-3000:]
        # the alert fires within its `for:` of the scraped series crossing the threshold, plus one
        # scrape and one evaluation interval (and this loop's own polling)
        assert fired - crossed <= for_s + scrape_s + eval_s + 1, (crossed - hung, fired - hung)
        # the run replaces the hung learner at its deadline and goes on: one failure, counted
        deadline = time.monotonic() + deadline_s(120)
        while time.monotonic() < deadline and not query(prom, f'ray_emcluster_actor_restarts_total{{run="{run}"}}'):
            time.sleep(1)
        time.sleep(3 * scrape_s)
        # every Grafana panel's query answers with the run's series
        answered = []
        for title, expr in panel_queries(run, "1m"):
            result = query(prom, expr)
            answered.append((title, expr, len(result)))
        empty = [(t, e) for t, e, n in answered if n == 0]
        print(f"panel expressions: {len(answered)} evaluated, {len(answered) - len(empty)} returned series; "
              f"EmclusterLearnerStalled fired {fired - hung:.1f} s after the hang, {fired - crossed:.1f} s after "
              f"the scraped gauge crossed {threshold_s} s")
        assert not empty, (empty, driver.poll(), (tmp_path / "driver.log").read_text()[-3000:])
        assert all(s["metric"].get("run") == run for s in query(prom, '{__name__=~"ray_emcluster_.*", run=~".+"}'))
    finally:
        if driver is not None and driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
        if server is not None:
            server.kill()
        stop_cluster(temp_dir)
