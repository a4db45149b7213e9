"""The README's performance table judges each target on the record it cites."""
from __future__ import annotations

import json
import shutil
import sys

import pytest

from conftest import ROOT

sys.path.insert(0, str(ROOT / "scripts"))
import bench_rows  # noqa: E402


@pytest.fixture
def bench(tmp_path, monkeypatch):
    copy = shutil.copytree(ROOT / "reports" / "bench", tmp_path / "bench")
    monkeypatch.setattr(bench_rows, "BENCH", copy)
    return copy


def _edit(bench, name, change) -> None:
    path = bench / f"{name}.json"
    record = json.loads(path.read_text())
    change(record)
    path.write_text(json.dumps(record))


@pytest.mark.parametrize("ratio, verdict", [(1.10, "**met**"), (1.20, "**not met**")])
def test_the_generator_target_follows_its_record(bench, ratio, verdict):
    _edit(bench, "generate_overhead", lambda r: r["median_generator_over_bare_time"].update({bench_rows.CHEAP_CODEC: ratio}))
    row = bench_rows.generate_overhead()
    assert f"{bench_rows.CHEAP_CODEC} ×{ratio:.2f}" in row
    assert row.endswith(f"{verdict} |")


def test_every_record_makes_its_rows_and_names_its_command(bench):
    table = bench_rows.speed_benchmarks()
    rows = table.splitlines()[2:]
    assert len(rows) >= len(bench_rows.ROWS)
    for name in ("startup", "sweep_plan", "generate_overhead", "eval_throughput", "sweep_overhead",
                 "dense_throughput", "mixture_restarts"):
        command = json.loads((bench / f"{name}.json").read_text())["command"]
        assert f"`{command}`" in table, name


def test_a_slow_help_is_not_met(bench):
    _edit(bench, "startup", lambda r: r["median_seconds"].update({"eval_help": 1.5}))
    row = bench_rows.startup()
    assert "slowest answer 1.50 s (`eval_help`" in row and "target ≤ 1 s **not met**" in row
