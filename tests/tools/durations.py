"""Sum tests/durations.json (kept by `pytest --record-durations`) per tier: `make test-durations`.

Prints each tier's test count and seconds, what that is as wall time on the gate's worker count,
and the slowest tests of each: python tests/tools/durations.py [--jobs 2] [--top 25]."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


TESTS = Path(__file__).resolve().parents[1]
GATE = ("unit", "ray", "system")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--file", type=Path, default=TESTS / "durations.json")
    ap.add_argument("--jobs", type=int, default=2, help="pytest-xdist workers (the gate's -n)")
    ap.add_argument("--top", type=int, default=25, help="how many of the slowest tests to list per tier")
    args = ap.parse_args(argv)
    if not args.file.exists():
        print(f"durations: {args.file}: no such file (pytest --record-durations writes it)", file=sys.stderr)
        return 2
    kept = json.loads(args.file.read_text())
    tiers: dict[str, dict[str, float]] = {}
    for nodeid, seconds in kept.items():
        tier = nodeid.split("/")[1] if nodeid.startswith("tests/") else "?"
        tiers.setdefault(tier, {})[nodeid] = seconds
    total = {"gate": 0.0, "full": 0.0}
    for tier in (*GATE, "full", *sorted(set(tiers) - {*GATE, "full"})):
        found = tiers.get(tier, {})
        s = sum(found.values())
        print(f"{tier:>7}: {len(found):4d} tests, {s:8.1f} s")
        total["gate" if tier in GATE else "full"] += s
    gate, full = total["gate"], total["gate"] + total["full"]
    print(f"   gate: {gate:8.1f} s of tests, about {gate / args.jobs / 60:.1f} min on {args.jobs} workers (make test)")
    print(f"   full: {full:8.1f} s of tests (make test-full: the gate, the full tier, the soak alone)")
    for name, members in (("gate", GATE), ("full tier", ("full",))):
        rows = sorted(((s, n) for t in members for n, s in tiers.get(t, {}).items()), reverse=True)[:args.top]
        print(f"slowest {len(rows)} of the {name}:")
        for s, n in rows:
            print(f"  {s:7.1f} s  {n}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
