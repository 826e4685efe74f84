"""The shipped configs are package data: in the wheel, and found by name from any directory."""
import shutil
import subprocess
import sys
import zipfile

from conftest import ROOT, emcluster

from emcluster_dist import config as config_mod


def test_the_wheel_carries_every_shipped_config(tmp_path):
    src = tmp_path / "src"            # a copy: setuptools builds in the source tree
    shutil.copytree(ROOT, src, symlinks=True, ignore=shutil.ignore_patterns(
        ".venv*", ".git", "runs", "build", "*.egg-info", "__pycache__", "docs", "tests", ".pytest_cache"))
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                            str(src), "-w", str(tmp_path)], capture_output=True, text=True, cwd=tmp_path)
    assert build.returncode == 0, build.stderr[-2000:]
    (wheel,) = tmp_path.glob("emcluster_dist-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = config_mod.builtin_configs()
    assert len(shipped) == 17 and {"chaos_soak", "corner_grid", "atari12", "atari12_ppt", "atari12_multihead", "minatar", "minatar_smoke", "walker_stock"} <= set(shipped)
    assert {f"emcluster_dist/configs/{n}.yaml" for n in shipped} <= names
    assert (ROOT / "configs").resolve() == config_mod.BUILTIN_CONFIGS     # the top-level folder is that one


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
