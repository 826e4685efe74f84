"""pip checks the image lock's hashes at install: a locked package whose hash differs is refused
(pip downloads from the package index; in-process checks of the locks: tests/unit/test_lock.py)."""

import sys
from pathlib import Path

import pytest

from conftest import ROOT, deadline_s, lock_hashes


sys.path.insert(0, str(ROOT / "requirements"))


import verify  # noqa: E402


REQ = ROOT / "requirements"

DEV, BASE = verify.read_lock(REQ / "dev.lock"), verify.read_lock(REQ / "base.lock")





def test_pip_checks_the_locked_hashes_at_install(tmp_path):
    """A locked package downloads with --require-hashes against the lock's hashes; the same with one
    hash changed is refused (what the image build does with every package)."""
    import subprocess

    text = (REQ / "base.lock").read_text()
    hashes = lock_hashes(text)["idna"]
    good = tmp_path / "good.txt"
    good.write_text(f"idna=={BASE['idna']} " + " ".join(f"--hash=sha256:{h}" for h in hashes) + "\n")
    bad = tmp_path / "bad.txt"
    bad.write_text(f"idna=={BASE['idna']} --hash=sha256:{'0' * 64}\n")
    pip = [sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--require-hashes", "-d"]
    ok = subprocess.run([*pip, str(tmp_path / "a"), "-r", str(good)], capture_output=True, text=True, timeout=deadline_s(300))
    if ok.returncode != 0 and "hash" not in ok.stderr.lower() and ("connection" in ok.stderr.lower()
                                                                   or "no matching distribution" in ok.stderr.lower()):
        pytest.skip(f"no package index reachable: {ok.stderr.strip().splitlines()[-1]}")
    assert ok.returncode == 0, ok.stderr
    refused = subprocess.run([*pip, str(tmp_path / "b"), "-r", str(bad)], capture_output=True, text=True, timeout=deadline_s(300))
    assert refused.returncode != 0 and "DO NOT MATCH THE HASHES" in refused.stderr, refused.stderr
    wheel = next(Path("/opt/wheels").glob("torch-*.whl"), None) if Path("/opt/wheels").is_dir() else None
    if wheel is not None and f"torch-{BASE['torch']}-" in wheel.name:     # the machine's own torch wheel
        import hashlib

        assert hashlib.sha256(wheel.read_bytes()).hexdigest() in lock_hashes(text)["torch"]
