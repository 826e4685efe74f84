"""TD3 learns a single pendulum (a learning threshold; tests/unit/test_td3.py has its mechanics)."""

import pytest

from conftest import CONFIGS, run_inline



@pytest.mark.slow
def test_td3_learns_a_single_pendulum():
    summary, obs, _, _ = run_inline(CONFIGS / "pendulum.yaml", "tasks.lengths=[1.0]", "em.strategy=single",
                                    "em.steps_per_m_step=2000", "em.iterations=9", "algorithm.warmup_steps=1000",
                                    "em.eval_episodes=10")
    returns = [float(r[0, 0]) for _, _, r, _ in obs.e_steps]
    assert returns[0] < -900                        # the untrained actor
    assert returns[-1] >= -200, returns              # at the end (docs/results.md: the same run on Ray)
