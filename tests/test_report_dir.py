"""A report directory that cannot be one is refused in one line, exit 2, before any
frame is read (`bodyx-eval ablate` and `bodyx-eval dense`)."""
from __future__ import annotations

import pytest

from bodyx_eval.cli import main


def _fails(command: str, args: list[str], capsys) -> str:
    assert main([command, *args]) == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith(f"bodyx-eval {command}: error: ")]
    assert len(errors) == 1 and not any("%|" in ln for ln in lines), lines   # no progress bar: nothing read
    return errors[0]


@pytest.mark.parametrize("command", ["ablate", "dense"])
def test_out_is_a_file(command, tiny_dataset, tmp_path, capsys):
    target = tmp_path / "a-file"
    target.write_text("keep me")
    line = _fails(command, [str(tiny_dataset), "--out", str(target)], capsys)
    assert "exists and is not a directory" in line and target.read_text() == "keep me"


@pytest.mark.parametrize("command", ["ablate", "dense"])
def test_out_is_a_dataset_directory(command, tiny_dataset, capsys):
    before = sorted(p.name for p in tiny_dataset.iterdir())
    line = _fails(command, [str(tiny_dataset), "--out", str(tiny_dataset)], capsys)
    assert "is a dataset directory" in line
    assert sorted(p.name for p in tiny_dataset.iterdir()) == before


@pytest.mark.parametrize("command", ["ablate", "dense"])
def test_out_cannot_be_written(command, tiny_dataset, tmp_path, capsys):
    blocker = tmp_path / "blocker"
    blocker.write_text("")
    line = _fails(command, [str(tiny_dataset), "--out", str(blocker / "report")], capsys)   # under a file
    assert "cannot write there" in line
