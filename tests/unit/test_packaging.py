"""The shipped configs are package data: in the wheel (found by name from any directory:
tests/system/test_cli_subprocess.py)."""

import shutil
import subprocess
import sys
import zipfile

from emcluster_dist import config as config_mod

from conftest import ROOT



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
    assert len(shipped) == len(list((ROOT / "configs").glob("*.yaml"))) and {
        "chaos_soak", "corner_grid", "atari12", "atari12_ppt", "atari12_multihead", "atari_one", "minatar",
        "minatar_smoke", "minatar4", "minatar4_ppt", "minatar4_sp", "walker_stock"} <= set(shipped)
    assert {f"emcluster_dist/configs/{n}.yaml" for n in shipped} <= names
    assert (ROOT / "configs").resolve() == config_mod.BUILTIN_CONFIGS     # the top-level folder is that one
