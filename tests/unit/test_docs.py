"""The docs stay true to the code: every config key and every metric tag is documented."""

import dataclasses
import re

from emcluster_dist import config as C

from conftest import ROOT



def test_every_config_key_is_in_docs_configs():
    doc = (ROOT / "docs" / "configs.md").read_text()
    classes = [C.Config, *C.TASK_CONFIGS.values(), *C.ALGORITHM_CONFIGS.values(), *C.SECTIONS.values(), C.WandbConfig]
    for cls in classes:
        for f in dataclasses.fields(cls):
            if f.name in C.KINDED or f.name in C.SECTIONS:
                continue
            assert f"| `{f.name}` |" in doc, f"{cls.__name__}.{f.name} is not documented in docs/configs.md"


def test_every_tensorboard_tag_is_in_the_glossary():
    source = (ROOT / "emcluster_dist" / "observe" / "tensorboard.py").read_text()
    doc = (ROOT / "docs" / "metrics.md").read_text()
    tags = re.findall(r'f?"((?:eval|em|train|perf)/[^"]*)"', source)
    assert len(tags) >= 10
    from emcluster_dist.tasks.scores import _WHERE

    tags = [t.replace("{n.tag}", tag) for t in tags for tag in ([w[0] for w in _WHERE.values()] if "{n.tag}" in t else [t])]
    for tag in tags:
        tag = re.sub(r"\{name\}", "<task>", tag)
        tag = re.sub(r"\{(?:p|r\.policy)\}", "<i>", tag)
        if "{k}" in tag:      # algorithm metrics, named by the algorithm
            continue
        assert f"`{tag}`" in doc, f"{tag} is not in docs/metrics.md"


def test_readme_shows_the_two_commands_and_ci_calls_make_test():
    readme = (ROOT / "README.md").read_text()
    assert "make run" in readme and "make test" in readme
    assert "make test" in (ROOT / ".ci" / "run").read_text()


def test_every_picture_the_docs_show_is_in_the_repository():
    for page in (ROOT / "docs").glob("*.md"):
        for target in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", page.read_text()):
            assert (page.parent / target).is_file(), f"{page.name} shows {target}, which is not there"


def test_every_upper_bound_on_a_count_is_in_docs_configs_table():
    """docs/configs.md "Upper bounds" lists each integer field's upper bound, as loading enforces it."""
    doc = (ROOT / "docs" / "configs.md").read_text()
    table = doc.split("## Upper bounds", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in table.splitlines():
        if line.startswith("| `"):
            keys, bound = line.strip("|").rsplit("|", 1)
            for key in re.findall(r"`([a-z_.]+)`", keys):
                rows[key] = int(bound.strip().replace(",", ""))
    owners = [*(("", C.Config),), *((s + ".", c) for s, c in C.SECTIONS.items()),
              *(("tasks.", c) for c in C.TASK_CONFIGS.values()), *(("algorithm.", c) for c in C.ALGORITHM_CONFIGS.values())]
    found = 0
    for prefix, cls in owners:
        for f in dataclasses.fields(cls):
            le = (f.metadata or {}).get("le")
            if le is not None and isinstance(le, int) and not isinstance(le, bool):
                assert rows.get(prefix + f.name) == le, f"{cls.__name__}.{f.name} <= {le} is not in the table"
                found += 1
    assert found >= 15 and set(rows) <= {p + f.name for p, c in owners for f in dataclasses.fields(c)}
