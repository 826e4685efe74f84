"""The monitoring stack against a real Prometheus (Debian's `prometheus` package: .ci/run installs it;
skipped where it is absent) scraping a real Ray head with the cluster token while a sweep runs two
runs of one config on it: every query of every Grafana panel answers one line per run (their
panels apart), the gauges read their known values, the stalled-learner alert fires on a hung
learner for its run alone, and the vanished-run alert fires for both runs once their driver is
killed."""

import json
import os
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





def panel_queries(config: str, runs: str, rate_interval: str) -> list[tuple[str, str]]:
    """(panel title, expression) of every Grafana panel target, its variables substituted as Grafana
    would with one config and the runs matching `runs` (a regex) selected: names of letters, digits,
    `_` and `-`, which need no escape in a regex or in PromQL's strings."""
    board = json.loads(DASHBOARD.read_text())
    out = []
    for panel in board["panels"]:
        for target in panel.get("targets", []):
            expr = (target["expr"].replace("$__rate_interval", rate_interval).replace("$config", config)
                    .replace("$run", runs))
            out.append((panel["title"], expr))
    return out


def query(port: int, expr: str) -> list[dict]:
    url = f"http://127.0.0.1:{port}/api/v1/query?" + urllib.parse.urlencode({"query": expr})
    with urllib.request.urlopen(url, timeout=5) as r:
        body = json.loads(r.read())
    assert body["status"] == "success", body
    return body["data"]["result"]


def firing(port: int, name: str) -> list[dict]:
    """The labels of each firing alert `name`."""
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/v1/alerts", timeout=5) as r:
        alerts = json.loads(r.read())["data"]["alerts"]
    return [a["labels"] for a in alerts if a["labels"]["alertname"] == name and a["state"] == "firing"]


@needs_prometheus
@pytest.mark.ray
@pytest.mark.slow
def test_a_real_prometheus_tells_a_sweeps_two_runs_apart_and_fires_the_stall_and_vanished_run_alerts(tmp_path):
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
    # stalled-learner and vanished-run alerts' thresholds and `for:` scaled to a two-minute job
    cfg = yaml.safe_load(mounted_prometheus_config(tmp_path, token_file).read_text())
    job = next(j for j in cfg["scrape_configs"] if j["job_name"] == "ray")
    job.pop("dns_sd_configs")
    job["static_configs"] = [{"targets": [f"127.0.0.1:{metrics}"], "labels": {"ray_node": "head"}}]
    cfg["scrape_configs"] = [job]
    cfg["global"] = {"scrape_interval": f"{scrape_s}s", "evaluation_interval": f"{eval_s}s"}
    rules = yaml.safe_load((DEPLOY / "rules.yml").read_text())
    alert = {r["alert"]: r for g in rules["groups"] for r in g["rules"] if "alert" in r}
    stall, vanished = alert["EmclusterLearnerStalled"], alert["EmclusterRunVanished"]
    assert stall["expr"].endswith("> 300") and stall["for"] == "1m" and vanished["for"] == "2m"
    threshold_s, for_s = 20, 5
    stall["expr"] = stall["expr"].replace("> 300", f"> {threshold_s}")
    stall["for"] = vanished["for"] = f"{for_s}s"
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
        # a sweep of two seeds of one TD3 config at once (a learner and a replay actor per policy: every
        # panel has a series), a watch deadline long enough for the stall alert to fire before the run
        # replaces the hung learner (the alert fired 34.5 s after the hang with one core taken: a 20 s
        # threshold crossed late by a report interval, then 5 s of for:)
        config, iterations = "prom_job", 400
        sweep = tmp_path / "sweep"
        driver = subprocess.Popen([sys.executable, "-m", "emcluster_dist", "sweep", "chaos_soak", "--seeds", "2",
                                   "--strategies", "em", "--parallel", "2", "--address", f"127.0.0.1:{gcs}",
                                   "--out", str(sweep), "--set", f"name={config}",
                                   "--set", f"em.iterations={iterations}", "--set", "faults.m_step_stall_s=60",
                                   "--set", "runtime.collectors=0", "--set", "runtime.collector_order=arrival"],
                                  env=env, cwd=ROOT, stdout=open(tmp_path / "driver.log", "w"),
                                  stderr=subprocess.STDOUT, start_new_session=True)

        def log() -> str:
            logs = [tmp_path / "driver.log", *sorted((sweep / "logs").glob("*.log"))]
            return "\n".join(p.read_text()[-1500:] for p in logs if p.exists())

        deadline = time.monotonic() + deadline_s(180)
        ids = {}
        while time.monotonic() < deadline and not (len(ids) == 2 and all(
                query(prom, f'ray_emcluster_iteration{{run="{rid}"}} >= 3') for rid in ids.values())):
            assert driver.poll() is None, log()
            ids = {d.name: json.loads((d / "run.json").read_text())["run_id"]
                   for d in sweep.glob("em-seed*") if (d / "run.json").exists()}
            time.sleep(1)
        assert len(ids) == 2 and ids["em-seed0"] != ids["em-seed1"], (ids, log())
        assert all(rid.startswith(f"{name}-") for name, rid in ids.items())
        runs = set(ids.values())
        for rid in runs:
            assert query(prom, f'ray_emcluster_iteration{{run="{rid}"}} >= 3'), f"Prometheus never saw {rid} at 3"
        # hang a learner inside its M-step: SIGSTOP, alive and silent
        raylet = next(p for p in procs.pids() if procs.program(p).endswith("/raylet") and temp_dir in procs.title(p))
        learners = chaos.actors_of(raylet)["learner"]
        assert len(learners) == 4, "not the sweep's 4 learners under the head's raylet"
        while True:
            hot = chaos.busy(learners)
            if hot:
                break
        os.kill(hot[0], signal.SIGSTOP)
        hung = time.monotonic()
        crossed = fired = None
        while time.monotonic() - hung < deadline_s(120) and fired is None:
            if crossed is None and query(prom, f'ray_emcluster_learner_stalled_seconds{{config="{config}"}} > {threshold_s}'):
                crossed = time.monotonic()
            stalled = firing(prom, "EmclusterLearnerStalled")
            if stalled:
                fired = time.monotonic()
            time.sleep(0.25)
        assert crossed is not None and fired is not None, log()
        # the alert fires within its `for:` of the scraped series crossing the threshold, plus one
        # scrape and one evaluation interval (and this loop's own polling); for the hung run alone
        assert fired - crossed <= for_s + scrape_s + eval_s + 1, (crossed - hung, fired - hung)
        (hurt,) = {a["run"] for a in stalled}
        assert hurt in runs and all(a["config"] == config for a in stalled)
        # the run replaces the hung learner at its deadline and goes on: one failure, counted for it
        deadline = time.monotonic() + deadline_s(120)
        while time.monotonic() < deadline and not query(prom, f'ray_emcluster_actor_restarts_total{{run="{hurt}"}}'):
            time.sleep(1)
        time.sleep(3 * scrape_s)
        # every Grafana panel's query, both runs selected, answers one line per run: panels apart
        answered, apart = [], []
        for title, expr in panel_queries(config, "|".join(sorted(runs)), "1m"):
            result = query(prom, expr)
            answered.append((title, expr, len(result)))
            seen = {r["metric"].get("run") for r in result}
            want = {hurt} if "failures" in title else runs       # only the hurt run failed and restarted
            apart.append((title, expr, seen == want))
        empty = [(t, e) for t, e, n in answered if n == 0]
        merged = [(t, e) for t, e, ok in apart if not ok]
        print(f"panel expressions: {len(answered)} evaluated, {len(answered) - len(empty)} returned series, "
              f"{len(answered) - len(merged)} one line per run; EmclusterLearnerStalled fired {fired - hung:.1f} s "
              f"after the hang, {fired - crossed:.1f} s after the scraped gauge crossed {threshold_s} s")
        assert not empty and not merged, (empty, merged, log())
        # the gauges read their known values: the planned iterations, both policies live, the tasks'
        # policies among them
        for title, expr in panel_queries(config, "|".join(sorted(runs)), "1m"):
            values = [float(r["value"][1]) for r in query(prom, expr)]
            if "planned_iterations" in expr:
                assert values == [iterations, iterations], (expr, values)
            if "live_policies" in expr:
                assert values == [2.0, 2.0], (expr, values)
            if "task_policy" in expr:
                assert len(values) == 4 and set(values) <= {0.0, 1.0}, (expr, values)
        series = query(prom, '{__name__=~"ray_emcluster_.*", run=~".+"}')
        assert {(s["metric"]["config"], s["metric"]["run"]) for s in series} == {(config, r) for r in runs}
        # the driver killed (its runs' series leave the scrape): the vanished-run alert fires for both
        os.killpg(driver.pid, signal.SIGKILL)
        killed = time.monotonic()
        gone = []
        while time.monotonic() - killed < deadline_s(90) and len(gone) < 2:
            gone = firing(prom, "EmclusterRunVanished")
            time.sleep(0.5)
        assert {a["run"] for a in gone} == runs and all(a["config"] == config for a in gone), gone
        print(f"EmclusterRunVanished fired for both runs {time.monotonic() - killed:.1f} s after the kill")
    finally:
        if driver is not None and driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
        if server is not None:
            server.kill()
        stop_cluster(temp_dir)
