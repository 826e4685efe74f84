"""The house rules that no import contract can state (pyproject.toml's [tool.importlinter] holds the
others): only observe/ writes files, and no option of the E-step reaches past em/ into the driver."""

from __future__ import annotations

import ast
from pathlib import Path


PACKAGE = Path(__file__).resolve().parents[2] / "emcluster_dist"

# methods that only files have, and module functions that write, move or delete files
FILE_METHODS = {"write_text", "write_bytes", "mkdir", "unlink", "rmdir", "touch", "symlink_to", "hardlink_to"}

MODULE_WRITERS = {("os", "replace"), ("os", "rename"), ("os", "remove"), ("os", "makedirs"), ("os", "fsync"),
                  ("shutil", "move"), ("shutil", "copy"), ("shutil", "copy2"), ("shutil", "copyfile"),
                  ("shutil", "rmtree"), ("np", "save"), ("np", "savez"), ("np", "savez_compressed"),
                  ("torch", "save"), ("pq", "write_table"), ("json", "dump"), ("yaml", "safe_dump")}


def _writes(tree: ast.AST) -> list[tuple[int, str]]:
    out = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        if isinstance(f, ast.Name) and f.id == "open":
            mode = node.args[1] if len(node.args) > 1 else next((k.value for k in node.keywords if k.arg == "mode"),
                                                                None)
            if isinstance(mode, ast.Constant) and isinstance(mode.value, str) and set(mode.value) & set("wax+"):
                out.append((node.lineno, f"open(..., {mode.value!r})"))
        elif isinstance(f, ast.Attribute):
            owner = f.value.id if isinstance(f.value, ast.Name) else None
            if f.attr in FILE_METHODS or (owner, f.attr) in MODULE_WRITERS:
                out.append((node.lineno, f.attr if owner is None or f.attr in FILE_METHODS else f"{owner}.{f.attr}"))
    return out


def test_only_observe_writes_files():
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE)
        if rel.parts[0] == "observe":
            continue
        offenders += [f"{rel}:{line} {what}" for line, what in _writes(ast.parse(path.read_text()))]
    assert offenders == []


def test_the_file_check_finds_a_write():
    tree = ast.parse("from pathlib import Path\nPath('x').write_text('y')\nopen('z', 'wb')\nopen('r')\n"
                     "import os\nos.replace('a', 'b')\n'a'.replace('a', 'b')\n")
    assert [what for _, what in _writes(tree)] == ["write_text", "open(..., 'wb')", "os.replace"]


def test_the_driver_names_no_e_step_option():
    """The racing, soft and automatic-n options are rules built in em/ (em/rules.py); the driver calls
    them blind, so none of their names or settings appears in it."""
    text = (PACKAGE / "driver.py").read_text()
    for word in ("racing", "soft", "auto", "Race", "em.e_step", "em.assignment", "n_policies ==", "ndim"):
        assert word not in text, word
    imports = [n for n in ast.walk(ast.parse(text)) if isinstance(n, (ast.Import, ast.ImportFrom))]
    em = {n.module for n in imports if isinstance(n, ast.ImportFrom) and n.module and n.module.startswith("emcluster_dist.em")}
    em |= {f"{n.module}.{a.name}" for n in imports if isinstance(n, ast.ImportFrom) and n.module == "emcluster_dist.em"
           for a in n.names}
    assert em == {"emcluster_dist.em", "emcluster_dist.em.rules"}      # one em module: the rules
