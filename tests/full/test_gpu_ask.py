"""A GPU learner gets a GPU from Ray and says when torch cannot use it (skipped without a CUDA device)."""

import pytest

from conftest import CONFIGS, ROOT, deadline_s


GPU_SCRIPT = """
import sys
import ray
from emcluster_dist import config as C
from emcluster_dist.runtime.ray_workers import WorkerStartFailed
sys.path.insert(0, "tests")
from conftest import ray_workers
ray.init(address="local", num_cpus=2, num_gpus=1, logging_level="ERROR")
cfg = C.load(sys.argv[1], ["tasks.lengths=[1.0]", "runtime.learner_gpus=0.5", "runtime.evaluators=1"])
try:
    workers = ray_workers(cfg, 1)
except WorkerStartFailed as e:
    print("REFUSED", e)
else:
    print("STARTED", ray.get(workers.learners[0].get_state.remote()).counters)
"""


@pytest.mark.ray
@pytest.mark.slow
def test_a_gpu_learner_gets_a_gpu_from_ray_and_says_when_torch_cannot_use_it(tmp_path):
    import subprocess
    import sys

    (tmp_path / "gpu.py").write_text(GPU_SCRIPT)
    out = subprocess.run([sys.executable, str(tmp_path / "gpu.py"), str(CONFIGS / "pendulum.yaml")],
                         capture_output=True, text=True, timeout=deadline_s(120), cwd=ROOT)
    lines = [l for l in out.stdout.splitlines() if l.startswith(("REFUSED", "STARTED"))]
    assert len(lines) == 1, out.stdout + out.stderr
    import torch

    if torch.cuda.is_available():
        assert lines[0].startswith("STARTED")
    else:   # Ray assigned the (declared) GPU: CUDA_VISIBLE_DEVICES=0, but this torch has no CUDA
        assert "sees no CUDA device (CUDA_VISIBLE_DEVICES=0" in lines[0] and "\n" not in lines[0]
