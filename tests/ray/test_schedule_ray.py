"""em.schedule overlap on Ray: the E-step's and the M-step's halves run at once and score what the
in-process run scores."""


import pytest

from emcluster_dist import config as C
from emcluster_dist.driver import Driver
from emcluster_dist.runtime.inline import InlineWorkers
from emcluster_dist.tasks import make_task_set

from conftest import CONFIGS, RecordingObserver, Watched, assert_same_e_steps, ray_workers


GRID = CONFIGS / "corner_grid.yaml"

OVERLAP = "em.schedule=overlap"


@pytest.mark.slow
def test_on_ray_the_halves_run_at_once_and_score_what_the_in_process_run_scores(ray_local):
    cfg = C.load(GRID, ["em.iterations=6", OVERLAP])
    names = make_task_set(cfg.tasks).names
    inline = RecordingObserver()
    Driver(cfg, names, InlineWorkers(cfg, 4), inline).run()
    workers = Watched(ray_workers(cfg, 4))
    try:
        on_ray = RecordingObserver()
        Driver(cfg, names, workers, on_ray).run()
    finally:
        workers.close()
    assert_same_e_steps(inline, on_ray)
    spans = {(kind, it): (start, end) for kind, it, start, end in workers.intervals}
    for it in range(1, 6):           # each overlapped E-step runs while its M-step does
        (e0, e1), (m0, m1) = spans["e", it], spans["m", it]
        assert e0 < m1 and m0 < e1, (it, spans["e", it], spans["m", it])
    assert spans["e", 1][0] > spans["m", 0][1]          # iteration 0 as in sync: E-step 1 waits for M-step 0
