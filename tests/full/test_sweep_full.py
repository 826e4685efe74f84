"""`emcluster sweep` beyond the gate's cases (tests/ray/test_sweep_ray.py, tests/system/test_sweep_e2e.py):
SIGTERM ends a sweep as Ctrl-C does, each run carries its hparams for TensorBoard's view, and a swept
config that persists its replay puts each run's replay in its own directory."""

import io
import signal

import pytest

from conftest import CONFIGS, stop_a_sweep


CHAIN = ["em.iterations=3", "runtime.evaluators=1", "observe.tensorboard=false"]


@pytest.mark.ray
@pytest.mark.slow
def test_sigterm_ends_a_sweep_within_seconds_keeping_its_runs_checkpoints(tmp_path):
    stop_a_sweep(tmp_path, signal.SIGTERM, 143)


def test_a_sweep_of_a_config_that_persists_its_replay_puts_each_runs_replay_in_its_directory(ray_local, tmp_path):
    """replay.persist in a swept config (configs/minatar.yaml has it, so that make results-minatar resumes its
    runs with their replays): each run's replay actors write under its own run directory."""
    from emcluster_dist import sweep
    from emcluster_dist.observe.checkpoints import CheckpointStore
    from emcluster_dist.observe.replay_segments import SegmentFiles

    from conftest import PENDULUM

    grid = [*PENDULUM, "em.n_policies=1", "em.iterations=1", "replay.persist=true", "observe.tensorboard=false"]
    result = sweep.run(str(CONFIGS / "pendulum.yaml"), grid, ["single"], 1, tmp_path, stream=io.StringIO())
    assert result["runs"] == ["single-seed0"] and not result["failed"], result
    run = tmp_path / "single-seed0"
    (state,) = CheckpointStore(run / "checkpoints").latest().states
    segments = SegmentFiles(run / "replay" / "policy_000").segments()
    assert state.counters["replay_rows"] == segments[-1][1] >= 300        # the M-step's rows, all on disk


@pytest.mark.slow
def test_each_run_of_a_sweep_carries_its_hparams_and_returns_for_tensorboards_hparams_view(ray_local, tmp_path):
    import json

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboard.plugins.hparams import plugin_data_pb2

    from emcluster_dist import sweep

    chain = ["em.iterations=2", "runtime.evaluators=1"]
    result = sweep.run(str(CONFIGS / "chain.yaml"), chain, ["em", "single"], 1, tmp_path, parallel=2,
                       stream=io.StringIO(), vary=["em.eval_episodes=1,2"])
    assert len(result["runs"]) == 4 and not result["failed"]
    for name in result["runs"]:
        events = EventAccumulator(str(tmp_path / name / "tb"), size_guidance={"tensors": 0, "scalars": 0})
        events.Reload()
        content = events.PluginTagToContent("hparams")
        start = plugin_data_pb2.HParamsPluginData.FromString(content["_hparams_/session_start_info"])
        hparams = {k: v.string_value or v.number_value for k, v in start.session_start_info.hparams.items()}
        strategy, episodes, seed = name.split("-")
        assert hparams == {"strategy": strategy, "em.eval_episodes": float(episodes.removeprefix("eval_episodes")),
                           "seed": 0.0}
        experiment = plugin_data_pb2.HParamsPluginData.FromString(content["_hparams_/experiment"]).experiment
        assert {m.name.tag for m in experiment.metric_infos} == {"hparams/final_return", "hparams/held_out_return"}
        summary = json.loads((tmp_path / name / "summary.json").read_text())
        final = events.Scalars("hparams/final_return")[-1]
        assert final.value == pytest.approx(summary["mean_return"]) and final.step == summary["env_steps"]
        assert events.Scalars("hparams/held_out_return")[-1].value == pytest.approx(summary["held_out_mean"])
