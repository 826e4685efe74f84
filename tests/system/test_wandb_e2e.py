"""observe.wandb offline (no network), read back from W&B's own run file: the same scalars and
pictures as TensorBoard, the resolved config, and a resumed run continuing the same W&B run with
steps that keep increasing."""

import json
import math
from pathlib import Path

import pytest

from emcluster_dist import config as C

from conftest import CONFIGS, emcluster


GRID = CONFIGS / "corner_grid.yaml"

W_AND_B_KEYS = {"_step", "_runtime", "_timestamp", "env_steps"}


def read_offline(path: Path) -> dict:
    """A W&B offline run file (run-ID.wandb): its id, config, history rows and summary."""
    from wandb.proto import wandb_internal_pb2 as pb
    from wandb.sdk.internal import datastore

    store = datastore.DataStore()
    store.open_for_scan(str(path))
    out = {"rows": [], "summary": {}, "config": {}}
    while (data := store.scan_data()) is not None:
        record = pb.Record()
        record.ParseFromString(data)
        kind = record.WhichOneof("record_type")
        if kind == "run":
            out["id"] = record.run.run_id
            out["project"] = record.run.project
            out["config"] = {i.key: json.loads(i.value_json) for i in record.run.config.update}
        elif kind == "history":
            out["rows"].append({i.key or "/".join(i.nested_key): json.loads(i.value_json) for i in record.history.item})
        elif kind == "summary":
            out["summary"].update({i.key or "/".join(i.nested_key): json.loads(i.value_json) for i in record.summary.update})
    return out


def segments(run_dir: Path) -> list[dict]:
    files = sorted((run_dir / "wandb").glob("offline-run-*/run-*.wandb"))
    return [read_offline(f) for f in files]


def scalars(row: dict) -> dict:
    """A row's scalars (a picture is logged as several keys under its tag, `tag/_type` among them)."""
    images = {k.rsplit("/", 1)[0] for k in row if k.endswith("/_type")}
    return {k: v for k, v in row.items() if k not in W_AND_B_KEYS and not any(k.startswith(i + "/") for i in images)}


@pytest.mark.ray
@pytest.mark.slow
def test_an_offline_w_and_b_run_holds_what_tensorboard_holds_and_resume_continues_it(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = tmp_path / "run"
    common = ["--run-dir", run, "--set", "runtime.num_cpus=2", "--set", "observe.wandb.mode=offline",
              "--set", "observe.plot_every=2"]
    first = emcluster("train", GRID, *common, "--set", "em.iterations=3")
    assert first.returncode == 0, first.stderr[-3000:]
    (line,) = [l for l in first.stdout.splitlines() if l.startswith("W&B: run ")]
    (seg,) = segments(run)
    (segment,) = (run / "wandb").glob("offline-run-*")
    assert line.endswith(f"offline in {segment}; upload with: wandb sync {segment}"), line
    assert line.startswith(f"W&B: run {seg['id']}, ") and seg["project"] == "emcluster_dist"

    # the resolved config is the W&B run's config
    saved = C.to_dict(C.from_dict(C.read_yaml(run / "config.yaml")))
    assert {k: seg["config"][k] for k in saved} == json.loads(json.dumps(saved))

    # every TensorBoard scalar is in W&B, at the same env_steps, with the same value; and no other
    acc = EventAccumulator(str(run / "tb"), size_guidance={"scalars": 0, "images": 0})
    acc.Reload()
    rows = seg["rows"]
    tb_tags = set(acc.Tags()["scalars"])
    assert len(tb_tags) > 40
    assert set().union(*(scalars(r) for r in rows)) == tb_tags
    for tag in tb_tags:
        for event in acc.Scalars(tag):
            logged = [r[tag] for r in rows if r["env_steps"] == event.step and tag in r]
            assert any(math.isclose(v, event.value, rel_tol=1e-6, abs_tol=1e-6) for v in logged), (tag, event)
    # and every picture: the assignment at each E-step, the plots every 2
    pictures = {k[:-len("/_type")] for r in rows for k, v in r.items() if k.endswith("/_type") and v == "image-file"}
    assert pictures == set(acc.Tags()["images"]) == {"em/assignment", "plots/learning_curve", "plots/assignments"}
    for tag in pictures:
        assert sorted(r["env_steps"] for r in rows if f"{tag}/_type" in r) == [e.step for e in acc.Images(tag)]
    summary = json.loads((run / "summary.json").read_text())
    assert seg["summary"]["mean_return"] == pytest.approx(summary["mean_return"])
    steps = [r["_step"] for r in rows]
    assert steps == list(range(len(rows)))

    # --resume continues the same W&B run, its steps going on from where the first segment stopped
    again = emcluster("train", GRID, *common, "--resume", "--set", "em.iterations=5")
    assert again.returncode == 0, again.stderr[-3000:]
    (later,) = set((run / "wandb").glob("offline-run-*")) - {segment}
    assert f"W&B: run {seg['id']} (resumed), offline in {later}; upload with: wandb sync --append {later}\n" \
        in again.stdout
    assert "wandb: WARNING" not in again.stdout + again.stderr
    first_seg, second = segments(run)
    assert first_seg["id"] == second["id"] == seg["id"]
    assert min(r["_step"] for r in second["rows"]) == max(steps) + 1
    assert [r["_step"] for r in second["rows"]] == sorted(r["_step"] for r in second["rows"])
    ends = json.loads((run / "summary.json").read_text())
    assert max(r["env_steps"] for r in second["rows"]) == ends["env_steps"] > max(r["env_steps"] for r in rows)
    assert json.loads((run / "wandb" / "run.json").read_text()) == {"id": seg["id"], "next_step": max(
        r["_step"] for r in second["rows"]) + 1}
