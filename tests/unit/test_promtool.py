"""promtool's checks of deploy/prometheus/ (the config, the rules and every alert's unit tests; Debian's
`prometheus` package, which .ci/run installs; skipped where it is absent). A real Prometheus
scraping a run: tests/full/test_prometheus.py."""

import shutil
import subprocess

import pytest
import yaml

from conftest import ROOT, mounted_prometheus_config


PROMETHEUS, PROMTOOL = shutil.which("prometheus"), shutil.which("promtool")

needs_prometheus = pytest.mark.skipif(
    not (PROMETHEUS and PROMTOOL), reason="no prometheus/promtool binary (Debian's `prometheus` package; .ci/run "
                                          "installs it with apt-get)")

DEPLOY = ROOT / "deploy" / "prometheus"





@needs_prometheus
def test_promtool_passes_the_deploy_config_the_rules_and_every_alerts_unit_tests(tmp_path):
    token = tmp_path / "token"
    token.write_text("x")
    checked = subprocess.run([PROMTOOL, "check", "config", mounted_prometheus_config(tmp_path, token)], capture_output=True, text=True)
    assert checked.returncode == 0 and "SUCCESS" in checked.stdout, checked.stdout + checked.stderr
    rules = subprocess.run([PROMTOOL, "check", "rules", DEPLOY / "rules.yml"], capture_output=True, text=True)
    assert rules.returncode == 0 and "SUCCESS: 8 rules found" in rules.stdout, rules.stdout + rules.stderr
    tested = subprocess.run([PROMTOOL, "test", "rules", "rules.test.yml"], capture_output=True, text=True,
                            cwd=DEPLOY)
    assert tested.returncode == 0 and "SUCCESS" in tested.stdout, tested.stdout + tested.stderr
    # every alert of rules.yml has a unit test that sees it fire, and one of a healthy series
    alerts = {r["alert"] for g in yaml.safe_load((DEPLOY / "rules.yml").read_text())["groups"] for r in g["rules"]}
    cases = yaml.safe_load((DEPLOY / "rules.test.yml").read_text())["tests"]
    fired = {t["alertname"] for c in cases for t in c["alert_rule_test"] if t["exp_alerts"]}
    assert fired == alerts
    assert all(len(c["input_series"]) >= 2 or any(not t["exp_alerts"] for t in c["alert_rule_test"]) for c in cases)
