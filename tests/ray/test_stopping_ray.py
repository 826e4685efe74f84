"""A driver that mutes its workers' output (after Ctrl-C or SIGTERM) prints no more of it."""

import sys
import time

import pytest

from conftest import deadline_s



@pytest.mark.ray
def test_a_driver_that_mutes_worker_output_prints_no_more_of_it(ray_local, capfd):
    """After Ctrl-C or SIGTERM the run's actors are killed inside their calls; what they print while
    dying is not shown (runner.stop_workers). Before the mute an actor's line reaches the driver."""
    import ray
    from ray._private.ray_logging import global_worker_stdstream_dispatcher as dispatcher

    from emcluster_dist.runtime import cluster

    @ray.remote(num_cpus=0)
    class Talker:
        def say(self, word: str) -> None:
            print(word, file=sys.stderr, flush=True)

    talker, saved, seen = Talker.remote(), list(dispatcher.handlers), ""
    try:
        ray.get(talker.say.remote("heard-before-the-mute"))
        deadline = time.time() + deadline_s(30)
        while "heard-before-the-mute" not in seen and time.time() < deadline:
            time.sleep(0.2)
            seen += capfd.readouterr().err
        assert "heard-before-the-mute" in seen
        cluster.mute_worker_output()
        ray.get(talker.say.remote("said-after-the-mute"))
        time.sleep(3)                            # Ray's log monitor forwards within about a second
        assert "said-after-the-mute" not in capfd.readouterr().err
    finally:
        dispatcher.handlers = saved
        ray.kill(talker)
