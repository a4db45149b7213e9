"""The README's reference tables are generated from the committed report
(scripts/readme_tables.py): a number there cannot drift from reports/paper."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("readme_tables", ROOT / "scripts" / "readme_tables.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.integration   # the committed report, re-judged
def test_the_readme_reference_tables_match_the_committed_report():
    assert _script().main(["--check"]) == 0


@pytest.mark.integration   # the committed report, re-judged
def test_the_check_fails_when_a_number_is_edited(tmp_path, monkeypatch):
    script = _script()
    text = script.README.read_text(encoding="utf-8")
    start = text.index("<!-- generated: reference-sets -->")
    edited = text[:start] + text[start:].replace("0.", "0.9", 1)
    readme = tmp_path / "README.md"
    readme.write_text(edited, encoding="utf-8")
    monkeypatch.setattr(script, "README", readme)
    assert script.main(["--check"]) == 1
