"""The dataset contract has one owner (`bodyx/contract.py`): docs/DATASET.md says what it
says, the writers write it, the readers read it, and no import cycle ties the modules."""
from __future__ import annotations

import ast
import re
import subprocess
import sys
from graphlib import CycleError, TopologicalSorter
from pathlib import Path

import pyarrow.parquet as pq

from bodyx import contract
from bodyx.parquet import arrow_schema

REPO = Path(__file__).resolve().parents[1]
DOC = (REPO / "docs" / "DATASET.md").read_text(encoding="utf-8")
PACKAGES = ("bodyx", "bodyx_eval", "generate", "bodyx_sweep")


def _section(title: str) -> str:
    start = DOC.index(f"## {title}")
    end = DOC.find("\n## ", start + 1)
    return DOC[start:] if end < 0 else DOC[start:end]


def _table(section: str) -> list[list[str]]:
    """The rows (cells stripped) of the first markdown table of a section, header and rule dropped."""
    rows = [line for line in section.splitlines() if line.startswith("|")]
    return [[c.strip() for c in line.strip("|").split("|")] for line in rows[2:]]


def _names(cell: str) -> list[str]:
    return re.findall(r"`([^`]+)`", cell)


def test_the_documented_schema_version_is_the_contracts():
    assert re.search(r"\(schema (\d+\.\d+)\)", DOC).group(1) == contract.SCHEMA_VERSION
    assert f"`{contract.PARQUET_SCHEMA_METADATA_KEY}`" in DOC


def test_the_documented_version_history_is_the_contracts():
    """One line per minor version, word for word the contract's, ending at its version."""
    documented = dict(re.findall(r"^- \*\*(\d+\.\d+)\*\*: (.+)$", _section("Version history"), re.M))
    assert documented == contract.SCHEMA_HISTORY
    assert list(documented)[-1] == contract.SCHEMA_VERSION


def test_the_documented_parquet_columns_are_the_contracts():
    documented = {}
    for cells in _table(_section("Parquet columns")):
        for name in _names(cells[0]):
            documented[name] = cells[1]
    assert list(documented) == list(contract.COLUMN_NAMES)
    assert documented == {c.name: c.doc_type for c in contract.COLUMNS}


def test_the_documented_manifest_keys_are_the_contracts():
    rows = _table(_section("manifest.json"))
    assert [_names(r[0])[0] for r in rows] == list(contract.MANIFEST_KEYS)
    cameras = next(r[1] for r in rows if _names(r[0]) == ["cameras"])
    listed = re.findall(r"[{,]\s*(\w+)", re.sub(r"\([^)]*\)|\[[^]]*\]", "", cameras))   # keys, not notes
    assert listed == list(contract.CAMERA_KEYS)


def test_the_documented_mcap_topics_are_the_contracts():
    documented = {}
    for cells in _table(_section("MCAP shards")):
        schema = _names(cells[1])[-1]
        for topic in _names(cells[0]):
            documented[topic] = (schema, cells[2])
    assert {t: s for t, (s, _) in documented.items()} == contract.MCAP_SCHEMAS
    for image in contract.IMAGE_TOPICS.values():
        content = documented[image.topic][1]
        assert (f"`{image.encoding}`" in content) or image.encoding == "png" and "`format: png`" in content
        assert f"`{image.frame_id}`" in content or image.schema == "foxglove.RawImage"
    assert f"`{contract.MANIFEST_METADATA}`" in DOC and f"`{contract.URDF_ATTACHMENT}`" in DOC


def test_a_written_shard_has_the_contracts_schema(tiny_dataset):
    shard = next((tiny_dataset / contract.SHARD_LAYOUT["parquet"][0]).glob("*.parquet"))
    schema = pq.read_schema(shard)
    expected = arrow_schema(schema.field("joints").type.list_size, contract.dataset_schema_version("png"))
    assert schema.names == expected.names and schema.metadata == expected.metadata
    assert all(schema.field(f.name).type.equals(f.type) for f in expected)   # list item names aside
    assert shard.relative_to(tiny_dataset).as_posix() == contract.shard_path("parquet", 0)


def test_the_contract_imports_nothing_but_the_standard_library():
    code = ("import sys; before = set(sys.modules); import bodyx.contract; "
            "print(' '.join(sorted(m.split('.')[0] for m in set(sys.modules) - before)))")
    loaded = set(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                                cwd=REPO).stdout.split())
    assert loaded - set(sys.stdlib_module_names) == {"bodyx"}


def _import_graph() -> dict[str, set[str]]:
    """Module -> the project modules it imports anywhere in its source (function-level
    imports included: a lazy import is still a dependency)."""
    files = {}
    for package in PACKAGES:
        for path in (REPO / package).rglob("*.py"):
            parts = path.relative_to(REPO).with_suffix("").parts
            files[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    graph: dict[str, set[str]] = {name: set() for name in files}
    for name, path in files.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                # `from package import submodule` depends on the submodule, anything else on the module
                targets = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in files else node.module
                           for a in node.names]
            else:
                continue
            graph[name] |= {t for t in targets if t in files and t != name}
    return graph


def test_the_import_graph_has_no_cycle():
    graph = _import_graph()
    assert graph["bodyx.contract"] == set()
    assert not any(m.startswith("generate") for m in set().union(*(graph[m] for m in graph if
                                                                     m.startswith("bodyx_eval")))), \
        "the evaluator never imports the generator"
    try:
        tuple(TopologicalSorter(graph).static_order())
    except CycleError as exc:
        raise AssertionError(f"import cycle: {' -> '.join(exc.args[1])}") from None
