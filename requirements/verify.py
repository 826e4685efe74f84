#!/usr/bin/env python3
"""Check that this interpreter's installed packages are the ones a lock file names.

    python requirements/verify.py requirements/dev.lock [--exact]
    python requirements/verify.py --without NAME requirements/base.lock   (prints the lock less NAME)
    python requirements/verify.py --version-of NAME requirements/base.lock

Every `name==version` line of the lock must be installed at exactly that version. With
`--exact`, nothing else may be installed either (pip and the project itself excepted), so that
the environment is the lock and only the lock. Prints one line per difference and exits 1 if
there is any, 0 otherwise.
"""
from __future__ import annotations

import re
import sys
import sysconfig
from importlib import metadata
from pathlib import Path

ALLOWED_EXTRA = {"pip", "emcluster-dist"}     # the installer, and the project installed on top of its lock
_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==(\S+)")


def canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def read_lock(path: Path) -> dict[str, str]:
    """{canonical name: version} of every pin in a pip-compile lock file."""
    pins = {}
    for line in path.read_text().splitlines():
        m = _PIN.match(line.strip())
        if m:
            pins[canonical(m.group(1))] = m.group(2)
    if not pins:
        raise SystemExit(f"{path}: no name==version lines")
    return pins


def without(text: str, name: str) -> str:
    """A lock's text less `name`'s entry: its pin line, the `--hash` lines continuing it and its
    `# via` comment lines (the CUDA image installs PyPI's torch, whose hashes are not the CPU
    build's, and the rest of the lock with its hashes)."""
    out, skipping = [], False
    for line in text.splitlines():
        m = _PIN.match(line.strip())
        if m:
            skipping = canonical(m.group(1)) == canonical(name)
        elif not line.startswith(" "):
            skipping = False
        if not skipping:
            out.append(line)
    return "\n".join(out) + "\n"


def installed() -> dict[str, str]:
    """{canonical name: version} of what pip installed into this interpreter's site-packages (not
    whatever else is on sys.path: Ray, once imported, adds the packages it vendors there)."""
    paths = sorted({sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]})
    return {canonical(d.metadata["Name"]): d.version for d in metadata.distributions(path=paths)
            if d.metadata["Name"]}


def differences(pins: dict[str, str], have: dict[str, str], exact: bool) -> list[str]:
    out = []
    for name, version in sorted(pins.items()):
        if name not in have:
            out.append(f"{name}=={version}: not installed")
        elif have[name] != version:
            out.append(f"{name}=={version}: {have[name]} is installed")
    if exact:
        out += [f"{name}=={have[name]}: installed but not in the lock"
                for name in sorted(set(have) - set(pins) - ALLOWED_EXTRA)]
    return out


def main(argv: list[str]) -> int:
    if len(argv) == 3 and argv[0] in ("--without", "--version-of"):
        lock = Path(argv[2])
        if argv[0] == "--without":
            sys.stdout.write(without(lock.read_text(), argv[1]))
            return 0
        version = read_lock(lock).get(canonical(argv[1]))
        if version is None:
            print(f"{lock}: no pin of {argv[1]}", file=sys.stderr)
            return 1
        print(version)
        return 0
    args = [a for a in argv if a != "--exact"]
    if len(args) != 1:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    lock = Path(args[0])
    diffs = differences(read_lock(lock), installed(), exact="--exact" in argv)
    for d in diffs:
        print(f"{lock}: {d}")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
