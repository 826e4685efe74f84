"""`emcluster sweep` and `emcluster plot` refusals (one line, exit 2) and the runs `--vary` plans,
in-process. Sweeps on Ray: tests/ray/test_sweep_ray.py, tests/system/test_sweep_e2e.py."""

from conftest import cli, CONFIGS, emcluster, one_error_line


CHAIN = ["em.iterations=3", "runtime.evaluators=1", "observe.tensorboard=false"]


def test_sweep_usage_errors_are_one_line_with_exit_code_2(tmp_path, capfd):
    out = cli(capfd, "sweep", CONFIGS / "chain.yaml", "--strategies", "em,best", "--out", tmp_path)
    assert out.returncode == 2 and "--strategies: unknown strategy 'best'" in one_error_line(out)
    out = cli(capfd, "sweep", CONFIGS / "chain.yaml", "--seeds", "0")
    assert out.returncode == 2 and "--seeds: must be >= 1" in one_error_line(out)
    out = cli(capfd, "sweep", CONFIGS / "chain.yaml", "--set", "em.iterations=-1")
    assert out.returncode == 2 and "em.iterations" in one_error_line(out)
    (tmp_path / "a_file").write_text("")
    out = cli(capfd, "sweep", CONFIGS / "chain.yaml", "--records", tmp_path / "a_file", "--out", tmp_path / "o")
    assert "--records" in one_error_line(out) and "not a directory" in one_error_line(out)
    assert not (tmp_path / "o").exists()


def test_plot_usage_errors_are_one_line_with_exit_code_2(tmp_path):
    out = emcluster("plot", tmp_path / "missing")
    assert out.returncode == 2 and "no such directory" in one_error_line(out)
    out = emcluster("plot", tmp_path)
    assert out.returncode == 2 and "no run directory in" in one_error_line(out)


def test_vary_plans_a_run_per_value_of_the_key_named_by_it():
    from emcluster_dist import sweep

    runs = sweep.plan(str(CONFIGS / "chain.yaml"), CHAIN, ["em", "random_fixed"], 2, ["em.n_policies=1,3"])
    names = [name for _, _, name, _ in runs]
    assert names == ["em-n_policies1-seed0", "em-n_policies1-seed1", "em-n_policies3-seed0", "em-n_policies3-seed1",
                     "random_fixed-n_policies1-seed0", "random_fixed-n_policies1-seed1",
                     "random_fixed-n_policies3-seed0", "random_fixed-n_policies3-seed1"]
    strategy, seed, _, extra = runs[3]
    assert (strategy, seed) == ("em", 1) and "em.n_policies=3" in extra and extra[-2:] == ["em.strategy=em", "seed=1"]
    assert sweep.split_values("1, [2,3],{a: 1, b: 2}") == ["1", "[2,3]", "{a: 1, b: 2}"]
    grid = sweep.plan(str(CONFIGS / "chain.yaml"), CHAIN, ["em"], 1, ["em.n_policies=1,2", "em.eval_episodes=1,3"])
    assert [name for _, _, name, _ in grid] == ["em-n_policies1-eval_episodes1-seed0", "em-n_policies1-eval_episodes3-seed0",
                                                "em-n_policies2-eval_episodes1-seed0", "em-n_policies2-eval_episodes3-seed0"]


def test_vary_errors_are_one_line_with_exit_code_2(tmp_path, capfd):
    out = cli(capfd, "sweep", CONFIGS / "chain.yaml", "--vary", "em.n_policies", "--out", tmp_path)
    assert out.returncode == 2 and "--vary em.n_policies: expected KEY=V1,V2" in one_error_line(out)
    out = cli(capfd, "sweep", CONFIGS / "chain.yaml", "--vary", "em.n_policies=2,0", "--out", tmp_path)
    assert out.returncode == 2 and "em.n_policies" in one_error_line(out)
    out = cli(capfd, "sweep", CONFIGS / "chain.yaml", "--vary", "seed=1,2", "--out", tmp_path)
    assert out.returncode == 2 and "use --seeds and --strategies" in one_error_line(out)
