"""The command line as a subprocess from another directory: a shipped config found by name, and an
unknown config name refused in one line naming the shipped ones."""

from conftest import emcluster



def test_a_shipped_config_is_found_by_name_from_any_directory(tmp_path):
    for spelling in ("chain", "chain.yaml", "configs/chain.yaml"):
        r = emcluster("tasks", spelling, cwd=tmp_path, timeout=120)
        assert r.returncode == 0, r.stderr
        assert r.stdout.startswith("chain: 10 tasks"), r.stdout
    (tmp_path / "chain.yaml").write_text("tasks: {kind: corner_grid}\n")     # a file of the user's wins
    r = emcluster("tasks", "chain.yaml", cwd=tmp_path, timeout=120)
    assert r.returncode == 0 and r.stdout.startswith("corner_grid: 12 tasks"), r.stdout


def test_an_unknown_config_name_is_one_line_naming_the_shipped_ones(tmp_path):
    r = emcluster("train", "nosuch", cwd=tmp_path, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    (line,) = r.stderr.strip().splitlines()
    assert line.startswith("emcluster: error: nosuch: no such config file") and "corner_grid" in line
    r = emcluster("tasks", "elsewhere/corner_grid.yaml", cwd=tmp_path, timeout=120)
    assert r.returncode == 2 and "elsewhere/corner_grid.yaml: no such config file" in r.stderr
