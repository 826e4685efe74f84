"""The suite's own layout: every test module lives in a tier folder (tests/conftest.py TIERS), a
unit-tier test starts no Ray and no training subprocess, and a test of the full tier that starts Ray
carries the `ray` mark. Read from the test files' syntax, so a test that would drift into the wrong
tier fails here before it ever runs (the unit tier's _tier_guard also stops one that calls ray.init)."""

from __future__ import annotations

import ast
from pathlib import Path

from conftest import STARTS_RAY, TIERS


TESTS = Path(__file__).resolve().parents[1]

# conftest helpers (and the one class) whose call starts a Ray instance or a CLI run that does
RAY_HELPERS = {"ray_workers", "run_on_ray", "smoke_run", "kill_9_and_resume", "stop_a_sweep", "RayWorkers", "Cluster"}
RAY_FIXTURES = {"ray_local", "undisturbed"}      # conftest's; the tier hook marks their users `ray`


def _strings(node: ast.AST) -> list[str]:
    return [e.value for e in node.elts if isinstance(e, ast.Constant) and isinstance(e.value, str)] \
        if isinstance(node, (ast.List, ast.Tuple)) else []


def _starts(node: ast.AST) -> list[tuple[int, str]]:
    """(line, what) for everything inside `node` that starts Ray or a Ray-starting CLI run."""
    found = []
    for n in ast.walk(node):
        if isinstance(n, ast.Call):
            f = n.func
            name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None
            owner = f.value.id if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) else None
            if (owner, name) == ("ray", "init"):
                found.append((n.lineno, "ray.init"))
            elif name in RAY_HELPERS or owner in RAY_HELPERS:
                found.append((n.lineno, f"{owner}.{name}" if owner in RAY_HELPERS else name))
            elif name == "emcluster" and n.args and isinstance(n.args[0], ast.Constant) and \
                    n.args[0].value in STARTS_RAY and not any(isinstance(a, ast.Constant) and a.value == "--help"
                                                              for a in n.args):
                found.append((n.lineno, f"emcluster {n.args[0].value} (a subprocess)"))
        words = _strings(n)
        for i in range(len(words) - 1):
            if words[i:i + 2] == ["ray", "start"]:
                found.append((n.lineno, "ray start (a subprocess)"))
            if words[i] == "emcluster_dist" and words[i + 1] in STARTS_RAY:
                found.append((n.lineno, f"python -m emcluster_dist {words[i + 1]} (a subprocess)"))
    return found


def _marks(decorators: list[ast.expr]) -> set[str]:
    out = set()
    for d in decorators:
        d = d.func if isinstance(d, ast.Call) else d
        if isinstance(d, ast.Attribute) and isinstance(d.value, ast.Attribute) and d.value.attr == "mark":
            out.add(d.attr)
    return out


def _module_marks(tree: ast.Module) -> set[str]:
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "pytestmark" for t in node.targets):
            values = node.value.elts if isinstance(node.value, (ast.List, ast.Tuple)) else [node.value]
            return _marks(values)
    return set()


def ray_starts(source: str) -> dict[str, tuple[set[str], list[tuple[int, str]]]]:
    """Per test function of a module: (its marks, what in it starts Ray), counting the module's own
    helper functions it calls (to any depth) and the Ray fixtures it asks for."""
    tree = ast.parse(source)
    functions = {n.name: n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))}
    fixtures = {name for name, f in functions.items() if "fixture" in {getattr(d.func if isinstance(d, ast.Call) else d,
                                                                               "attr", None) for d in f.decorator_list}}

    def reach(name: str, seen: set[str]) -> list[tuple[int, str]]:
        f = functions[name]
        out = _starts(f) + [(f.lineno, f"the {a.arg} fixture") for a in f.args.args if a.arg in RAY_FIXTURES]
        called = {c.func.id for c in ast.walk(f) if isinstance(c, ast.Call) and isinstance(c.func, ast.Name)}
        used = called | {a.arg for a in f.args.args if a.arg in fixtures}
        for other in sorted(used & functions.keys() - seen - {name}):
            out += reach(other, seen | {name, other})
        return out

    module = _module_marks(tree)
    return {name: (module | _marks(f.decorator_list) | ({"ray"} if {a.arg for a in f.args.args} & RAY_FIXTURES else set()),
                   reach(name, {name}))
            for name, f in functions.items() if name.startswith("test_") and f in tree.body}


def test_every_test_module_lives_in_a_tier():
    strays = [str(p.relative_to(TESTS)) for p in TESTS.rglob("test_*.py")
              if p.relative_to(TESTS).parts[0] not in TIERS]
    assert not strays, f"test modules outside every tier folder ({', '.join(TIERS)}): {strays}"


def test_no_unit_test_starts_ray_or_a_training_subprocess():
    offenders = [f"tests/unit/{p.name}::{name}: line {line}: {what}"
                 for p in sorted((TESTS / "unit").glob("test_*.py")) if p.name != Path(__file__).name
                 for name, (_, starts) in ray_starts(p.read_text()).items() for line, what in starts]
    assert not offenders, "unit-tier tests that start Ray belong in tests/ray, tests/system or tests/full:\n" + \
        "\n".join(offenders)


def test_every_full_tier_test_that_starts_ray_carries_the_ray_mark():
    unmarked = [f"tests/full/{p.name}::{name} ({starts[0][1]}, line {starts[0][0]})"
                for p in sorted((TESTS / "full").glob("test_*.py"))
                for name, (marks, starts) in ray_starts(p.read_text()).items() if starts and "ray" not in marks]
    assert not unmarked, "full-tier tests that start Ray without @pytest.mark.ray:\n" + "\n".join(unmarked)


def test_the_reader_sees_every_way_a_test_starts_ray():
    source = '''
import pytest
from conftest import emcluster, ray_workers

def helper(cfg):
    return ray_workers(cfg, 2)

@pytest.fixture
def started(tmp_path):
    return emcluster("sweep", "chain", "--out", tmp_path)

def test_a(ray_local): pass
def test_b(): helper(None)
def test_c(started): pass
def test_d(): subprocess.run([sys.executable, "-m", "emcluster_dist", "soak", "x"])
def test_e(): subprocess.run(["ray", "start", "--head"])
@pytest.mark.ray
def test_f(): ray.init()
def test_g(): emcluster("tasks", "chain"); emcluster("train", "--help")
def test_h(): emcluster("bench", "plan")
'''
    found = ray_starts(source)
    assert {k: bool(v[1]) for k, v in found.items()} == {"test_a": True, "test_b": True, "test_c": True,
                                                         "test_d": True, "test_e": True, "test_f": True,
                                                         "test_g": False, "test_h": True}
    assert found["test_f"][0] == {"ray"} and [w for _, w in found["test_h"][1]] == ["emcluster bench (a subprocess)"]
