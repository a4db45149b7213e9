"""Property-based fuzz of both CLIs (hypothesis): whatever the arguments, a command
returns 0, 1 or 2 and never lets an exception (a traceback) out.

Arguments are drawn from each CLI's own options with hostile values (empty, huge,
negative, non-finite, not UTF-8-safe, JSON of the wrong shape) and hostile paths (a
file, a directory, a missing path, the tiny dataset). Outputs always point where
nothing can be written (under a file), so an argument list that happens to be valid is
refused at its output before it renders or reads frames: the fuzz stays fast.
"""
from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bodyx_eval.cli import main as eval_main
from generate.cli import main as generate_main

VALUES = st.one_of(
    st.sampled_from(["", "0", "-1", "1", "3", "1e309", "inf", "-inf", "nan", "x", "1,2", "{}", "[]", "null",
                     '{"name":"grid","bins":"x"}', '{"name":"grid","bins":[0,2]}', '{"name":"nope"}', "[1,",
                     "paper", "parquet,parquet", "parquet,mcap", "world.n_objects=", "=", "a=b", "\x00"]),
    st.text(max_size=12),
    st.integers(-10**6, 10**6).map(str),
)

GENERATE_OPTIONS = ["--preset", "--seed", "--episodes", "--frames-per-episode", "--width", "--height",
                    "--renderer", "--format", "--set", "--config", "--workers"]
EVAL_COMMANDS = {
    "verify": ["--deep", "--no-progress"],
    "ablate": ["--attributes", "--classifiers", "--quantizer", "--failure-policy", "--normalization", "--seed",
               "--max-frames", "--workers", "--format", "--centre", "--min-valid", "--figures", "--first-episodes",
               "--attribute-params"],
    "dense": ["--patch", "--stride", "--classifiers", "--failure-policy", "--normalization", "--quantizer",
              "--max-fit", "--seed", "--max-frames", "--workers", "--attribute-params"],
    "view": ["--max-frames", "--episodes", "--voxel", "--results"],
}
FLAGS = {"--deep", "--no-progress", "--rebuild", "--no-figures", "--quiet", "--resume"}


@pytest.fixture(scope="module")
def places(tiny_dataset, tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("fuzz")
    (root / "a-file").write_text("not a dataset")
    (root / "empty").mkdir()
    (root / "latin1.toml").write_bytes("a = 'größe'".encode("latin-1"))
    return {"file": root / "a-file", "dir": root / "empty", "missing": root / "missing", "dataset": tiny_dataset,
            "latin1": root / "latin1.toml", "unwritable": root / "a-file" / "out"}


def _options(names: list[str], places: dict[str, Path]):
    path = st.sampled_from(sorted(places)).map(lambda k: str(places[k]))
    pair = st.tuples(st.sampled_from(names), st.one_of(VALUES, path))
    return st.lists(pair, max_size=5).map(
        lambda pairs: [x for name, value in pairs for x in ([name] if name in FLAGS else [name, value])])


def _exit_code(run, argv: list[str]) -> int:
    try:
        return run(argv)
    except SystemExit as exc:   # argparse: usage errors exit 2
        return exc.code if isinstance(exc.code, int) else 2


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_bodyx_generate_never_raises(places, data):
    argv = data.draw(_options(GENERATE_OPTIONS, places)) + ["--out", str(places["unwritable"])]
    assert _exit_code(generate_main, argv) in (0, 1, 2)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_bodyx_eval_never_raises(places, data):
    command = data.draw(st.sampled_from(sorted(EVAL_COMMANDS)))
    target = data.draw(st.sampled_from(["file", "dir", "missing", "dataset"]))
    argv = [command, str(places[target]), *data.draw(_options(EVAL_COMMANDS[command], places))]
    if command in ("ablate", "dense"):
        argv += ["--out", str(places["unwritable"])]
    elif command == "view":
        argv += ["--out", str(places["unwritable"]) + ".rrd"]
    assert _exit_code(eval_main, argv) in (0, 1, 2)
