import pytest

from emcluster_dist import config as C
from emcluster_dist.config import ConfigError

from conftest import CONFIGS



def test_shipped_configs_load_with_paper_settings():
    grid = C.load(CONFIGS / "corner_grid.yaml")
    assert grid.tasks.kind == "corner_grid" and grid.tasks.size == 7 and len(grid.tasks.goals) == 12
    assert grid.tasks.eval_max_steps == 7 and grid.tasks.train_max_steps == 50
    assert (grid.algorithm.alpha, grid.algorithm.gamma, grid.algorithm.epsilon0) == (0.2, 0.9, 0.2)
    assert grid.algorithm.epsilon_decay == 1e-6
    assert (grid.em.n_policies, grid.em.steps_per_m_step, grid.em.eval_episodes) == (4, 500, 3)
    chain = C.load(CONFIGS / "chain.yaml")
    assert chain.tasks.kind == "chain" and chain.tasks.length == 51 and chain.tasks.start == 25
    assert chain.tasks.reward_periods == [16, 0, 2, 4, 8]


def test_every_shipped_config_loads_and_the_pendulum_baselines_share_table_1():
    configs = {p.stem: C.load(p) for p in sorted(CONFIGS.glob("*.yaml"))}
    assert {"chain", "corner_grid", "pendulum", "pendulum_multihead", "pendulum_pcgrad"} <= set(configs)
    em = configs["pendulum"].algorithm
    for name, kind, hidden in (("pendulum_multihead", "multihead_td3", [96, 64]),
                               ("pendulum_pcgrad", "pcgrad_td3", [128, 128])):
        cfg = configs[name]
        assert (cfg.algorithm.kind, cfg.algorithm.hidden, cfg.em.strategy) == (kind, hidden, "single")
        for key in ("lr", "batch_size", "update_rate", "policy_delay", "exploration_noise", "target_noise", "gamma",
                    "tau", "warmup_steps", "buffer_capacity"):
            assert getattr(cfg.algorithm, key) == getattr(em, key), key


@pytest.mark.parametrize("config, size", [("pendulum_reduced_em_multihead.yaml", 13_737),
                                          ("pendulum_reduced_em_pcgrad.yaml", 13_711)])
def test_em_with_multi_task_policies_is_the_reduced_pendulum_run_with_policies_of_matched_size(config, size):
    from emcluster_dist.algorithms import make_algorithm
    from emcluster_dist.algorithms.td3 import parameter_count
    from emcluster_dist.observe.run_dir import flatten
    from emcluster_dist.tasks import make_task_set

    plain, multi = C.load(CONFIGS / "pendulum_reduced.yaml"), C.load(CONFIGS / config)
    a, b = flatten(C.to_dict(plain)), flatten(C.to_dict(multi))
    # the same run but for the algorithm: its kind and the multi-task settings (keys TD3 lacks)
    assert {k for k in set(a) | set(b) if a.get(k) != b.get(k)} - set(b).difference(a) == \
        {"name", "algorithm.kind", "algorithm.hidden"}
    task_set = make_task_set(plain.tasks)
    sizes = [parameter_count(algo.actor, algo.critic1, algo.critic2)
             for algo in (make_algorithm(cfg.algorithm, task_set) for cfg in (plain, multi))]
    assert sizes == [13_571, size] and 0 <= size / sizes[0] - 1 < 0.02, sizes


def test_set_overrides_parse_yaml_values():
    cfg = C.load(CONFIGS / "corner_grid.yaml",
                 ["tasks.goals=[[0,0],[8,8]]", "tasks.size=9", "em.n_policies=2", "seed=7", "name=x"])
    assert cfg.tasks.goals == [[0, 0], [8, 8]] and cfg.tasks.size == 9
    assert cfg.em.n_policies == 2 and cfg.seed == 7 and cfg.name == "x"


def test_set_kind_switches_to_that_kinds_defaults():
    cfg = C.load(CONFIGS / "corner_grid.yaml", ["tasks.kind=chain"])
    assert cfg.tasks.kind == "chain" and cfg.tasks.length == 51


@pytest.mark.parametrize("overrides, message", [
    (["em.n_policy=3"], "em.n_policy: unknown key"),
    (["bogus=1"], "bogus: unknown key"),
    (["em.n_policies=two"], "em.n_policies: expected int"),
    (["em.n_policies=2.5"], "em.n_policies: expected int"),
    (["em.n_policies=0"], "em.n_policies: must be >= 1"),
    (["em.strategy=best"], "em.strategy: must be one of"),
    (["algorithm.alpha=0"], "algorithm.alpha: must be > 0.0"),
    (["algorithm.gamma=1.5"], "algorithm.gamma: must be <= 1.0"),
    (["algorithm.kind=ppo"], "algorithm.kind: unknown algorithm kind 'ppo'"),
    (["tasks.kind=atari_100"], "tasks.kind: unknown tasks kind"),
    (["tasks.goals=[[0,0],[9,9]]"], "tasks.goals[1]: [9, 9] lies outside the 7x7 grid"),
    (["tasks.goals=[[3,3]]"], "tasks.goals[0]: [3, 3] is the start cell"),
    (["tasks.goals=[[0,0],[0,0]]"], "tasks.goals[1]: [0, 0] repeats tasks.goals[0]"),
    (["tasks.goals=[[0,0,0]]"], "tasks.goals[0]: a cell is [x, y]"),
    (["tasks.start=[7,0]"], "tasks.start: [7, 0] lies outside"),
    (["runtime.address=auto", "runtime.num_cpus=2"], "runtime.num_cpus: sets the CPUs of a local instance"),
    (["runtime.evaluators=0"], "runtime.evaluators: must be >= 1"),
    (["observe.tensorboard=yes please"], "observe.tensorboard: expected bool"),
    (["em.iterations"], "expected KEY=VALUE"),
    (["a.b.c.d=1"], "KEY is 'name', 'seed', 'section.key' or 'section.part.key'"),
    (["a.b.c=1"], "a: unknown key"),
    (["em=3"], "em: expected a mapping"),
    ([f"seed={2**63}"], "seed: must be < 9223372036854775808"),
    (["name=../.."], "name: '../..' is not a plain name"),
    (["name=.hidden"], "name: '.hidden' is not a plain name"),
    (["tasks.goals=[[0,0],[1,1],[0,0]]"], "tasks.goals[2]: [0, 0] repeats tasks.goals[0]"),
    (["tasks.kind=pendulum", "algorithm.kind=td3", "tasks.lengths=[0.8,1.2,0.8]"],
     "tasks.lengths[2]: 0.8 repeats tasks.lengths[0]"),
    (["tasks.kind=chain", "tasks.reward_periods=[2,4,2]"], "tasks.reward_periods[2]: 2 repeats tasks.reward_periods[0]"),
    (["tasks.kind=chain", f"tasks.reward_periods={list(range(1001))}"],
     "tasks.reward_periods: 1,001 entries; a task set takes at most 1,000"),
])
def test_bad_values_are_refused_naming_the_field(overrides, message):
    with pytest.raises(ConfigError) as err:
        C.load(CONFIGS / "corner_grid.yaml", overrides)
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_chain_start_must_lie_between_the_goals():
    with pytest.raises(ConfigError, match="tasks.start: must lie strictly between"):
        C.load(CONFIGS / "chain.yaml", ["tasks.start=50"])


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(ConfigError, match="no such config file"):
        C.load(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("em: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        C.load(bad)


def test_resolved_config_round_trips():
    cfg = C.load(CONFIGS / "chain.yaml", ["em.iterations=3"])
    assert C.from_dict(C.to_dict(cfg)) == cfg


def test_float_fields_accept_yaml_exponent_strings():
    # PyYAML reads 1e-6 (no dot) as a string.
    assert C.load(None, ["algorithm.epsilon_decay=1e-6"]).algorithm.epsilon_decay == 1e-6


@pytest.mark.parametrize("override,message", [
    ("algorithm.lr=.nan", "algorithm.lr: must be a finite number, got nan"),
    ("algorithm.tau=-.inf", "algorithm.tau: must be a finite number, got -inf"),
    ("tasks.lengths=[1.0, .inf]", "tasks.lengths[1]: must be a finite number, got inf"),
    ("em.eval_episodes=.nan", "em.eval_episodes: expected int, got nan"),
    ("faults.eval_timeout_s=.inf", "faults.eval_timeout_s: expected float or null, got inf"),
])
def test_non_finite_config_values_are_refused_naming_the_field(override, message):
    with pytest.raises(C.ConfigError) as e:
        C.load(CONFIGS / "pendulum.yaml", [override])
    assert str(e.value) == message


@pytest.mark.parametrize("override,message", [
    ("observe.plot_every.x=1", "observe.plot_every: is not a section, expected int, got {'x': 1}"),
    ("observe.wandb.mode=offline", None),
])
def test_a_three_part_key_on_a_plain_field_says_it_is_not_a_section(override, message):
    if message is None:
        assert C.load(CONFIGS / "corner_grid.yaml", [override]).observe.wandb.mode == "offline"
        return
    with pytest.raises(C.ConfigError) as e:
        C.load(CONFIGS / "corner_grid.yaml", [override])
    assert str(e.value) == message


def test_yaml_aliases_and_duplicate_keys_are_refused_in_one_line_and_long_values_shown_cut(tmp_path, capfd):
    """A config never needs YAML aliases (387 bytes of nested anchors took 11 s and 1.08 GB, and the
    error then printed a 52 MB "line") nor a key twice (YAML keeps the last, silently); an error shows
    a long value cut short."""
    import time

    from conftest import cli, one_error_line

    bomb = tmp_path / "bomb.yaml"
    levels = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    levels += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 9)]
    bomb.write_text("\n".join(levels) + "\n")
    start = time.monotonic()
    line = one_error_line(cli(capfd, "train", bomb))
    assert time.monotonic() - start < 5 and len(line) < 200
    assert line == f"emcluster: error: {bomb}: line 2: an alias (*name); a config spells each value out"
    twice = tmp_path / "twice.yaml"
    twice.write_text("seed: 1\nem:\n  n_policies: 2\n  n_policies: 3\n")
    assert one_error_line(cli(capfd, "train", twice)).endswith(
        f"{twice}: line 4: 'n_policies' is given twice in one mapping (first on line 3)")
    assert one_error_line(cli(capfd, "train", "corner_grid", "--set", "em={a: 1, a: 2}")).endswith(
        "--set em: line 1: 'a' is given twice in one mapping (first on line 1)")
    long = one_error_line(cli(capfd, "train", "corner_grid", "--set", f"em.n_policies={list(range(10_000))}"))
    assert long.endswith("em.n_policies: expected int or 'auto' | 'grow', got [0, 1, 2, 3, 4, 5, ...]")
    assert C.load(CONFIGS / "corner_grid.yaml").em.n_policies == 4          # the shipped configs use neither


def test_task_parameters_equal_to_six_digits_are_one_task_and_cpu_shares_have_a_floor():
    with pytest.raises(ConfigError, match=r"tasks.lengths\[1\]: 1.00000001 is 1.0 \(tasks.lengths\[0\]\) to 6 "
                                          "significant digits: one task twice"):
        C.load(CONFIGS / "pendulum.yaml", ["tasks.lengths=[1.0, 1.00000001]"])
    assert C.load(CONFIGS / "pendulum.yaml", ["tasks.lengths=[1.0, 1.001]"]).tasks.lengths == [1.0, 1.001]
    with pytest.raises(ConfigError, match=r"tasks.leg_lengths\[2\]: 25.0000001 is 25.0"):
        C.load(CONFIGS / "bipedal_legs.yaml", ["tasks.leg_lengths=[25.0, 35.0, 25.0000001]"])
    # the floor an even split has (0.02 CPU per actor) holds for shares given too, all three at once included
    with pytest.raises(ConfigError, match=r"runtime.learner_cpus: must be >= 0.02, got 0.001"):
        C.load(CONFIGS / "corner_grid.yaml", ["runtime.learner_cpus=0.001", "runtime.evaluator_cpus=0.001",
                                              "runtime.collector_cpus=0.001"])
