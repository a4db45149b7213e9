"""Property-based fuzz of both CLIs (hypothesis): whatever the arguments, a command
returns 0, 1 or 2 and never lets an exception (a traceback) out.

Arguments are drawn from each CLI's own options with hostile values (empty, huge,
negative, non-finite, not UTF-8-safe, JSON of the wrong shape) and hostile paths (a
file, a directory, a missing path, the tiny dataset). Outputs always point where
nothing can be written (under a file), so an argument list that happens to be valid is
refused at its output before it renders or reads frames: the fuzz stays fast.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest
import rerun.chunk as rc
from hypothesis import HealthCheck, event, given, settings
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
               "--max-frames", "--workers", "--format", "--centre", "--min-valid", "--figures", "--episodes",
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


# ----------------------------------------------------------------------------------------
# bodyx-eval, sub-command by sub-command: each flag drawn with values of its own kind
# (valid ones and hostile ones), outputs in a fresh place, so an accepted argument list
# really runs. A fixed tail keeps any accepted run small: argparse keeps an option's last
# value, so the drawn values are still parsed and checked, and the tail's are used
# (ablate/dense: 5 frames, one worker, no figures, which stop at "no posture cell has >= 5
# visits" after the tables are built; view: 2 frames).
FUZZ_EXAMPLES = int(os.environ.get("BODYX_FUZZ_EXAMPLES", "25"))
BAD_UTF8 = os.fsdecode(b"bad\xff")

COUNT = st.one_of(st.integers(-3, 60).map(str),
                  st.sampled_from(["0", "-1", "4294967295", "4294967296", "99999999999999999999", "1e3", "1.5",
                                   "", " 7", "nan", "x"]))
NUMBER = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr),
                   st.sampled_from(["0", "-0", "1e-300", "0.001", "0.0009", "0.05", "10", "10.5", "inf", "nan", "",
                                    "1,2"]))
INT_LIST = st.one_of(st.lists(st.integers(-2, 4), min_size=1, max_size=3).map(lambda v: ",".join(map(str, v))),
                     st.sampled_from(["1,,2", ",", "", "0,0", "a,b", "0, 1", "99999999999999999999"]))
JSON = st.sampled_from(["grid", "kmeans", "nope", "", "{}", "[]", "null", "{", '{"name":"grid","bins":[1,1]}',
                        '{"name":"grid","bins":[0,2]}', '{"name":"grid","bins":"x"}', '{"luminance": {}}',
                        '{"disparity": {"matcher": "bm"}}', '{"nope": {}}', '{"luminance": 5}'])


def _names(valid: list[str]):
    one = st.one_of(st.sampled_from(valid), st.sampled_from(["", "nope", "zero", "random@0", "random@-1",
                                                             "random@16", "random@nan", BAD_UTF8]))
    return st.lists(one, min_size=1, max_size=3)


def _choice(valid: list[str]):
    return st.one_of(st.sampled_from(valid), st.sampled_from(["", "nope", valid[0].upper()]))


def _eval_flags(command: str) -> dict[str, object]:
    """flag -> a strategy for its value (a list: several values, nargs="+"; None: a switch)."""
    from bodyx_eval.attributes import ATTRIBUTES
    from bodyx_eval.classifiers import classifier_names
    from bodyx_eval.variance import FAILURE_POLICIES, NORMALIZATIONS

    common = {"--seed": COUNT, "--max-frames": COUNT, "--workers": COUNT, "--quantizer": JSON,
              "--attribute-params": JSON, "--failure-policy": _names(list(FAILURE_POLICIES)), "--rebuild": None}
    if command == "ablate":
        return {**common, "--attributes": _names(sorted(ATTRIBUTES)), "--classifiers": _names(classifier_names()),
                "--normalization": st.lists(_choice(list(NORMALIZATIONS)), min_size=1, max_size=2),
                "--min-valid": COUNT, "--episodes": COUNT, "--centre": COUNT, "--format": _choice(["parquet", "mcap"]),
                "--figures": _choice(["first", "all", "none"]), "--report-only": None}
    if command == "dense":
        return {**common, "--patch": COUNT, "--stride": COUNT, "--max-fit": COUNT,
                "--classifiers": _names(["paper", "gmm-map", "chance"]),
                "--normalization": _choice(list(NORMALIZATIONS)), "--no-figures": None}
    if command == "view":
        return {"--max-frames": COUNT, "--episodes": INT_LIST, "--voxel": NUMBER}
    return {"--deep": None, "--no-progress": None}


def _drawn_options(data, command: str, paths) -> list[str]:
    flags = _eval_flags(command)
    if command == "view":
        flags["--results"] = paths
    argv: list[str] = []
    for name in data.draw(st.lists(st.sampled_from(sorted(flags)), max_size=5)):
        strategy = flags[name]
        value = [] if strategy is None else data.draw(strategy)
        argv += [name, *value] if isinstance(value, list) else [name, value]
    return argv


def _accepted_or_one_line(command: str, argv: list[str], capsys) -> int:
    """Run `bodyx-eval argv`: the exit code is 0, 1 or 2, nothing is raised, no traceback is
    printed, and a failure is exactly one line naming the sub-command (or bodyx-eval); but
    `verify`'s 1 is its list of problems on stdout, ending in the count."""
    code = _exit_code(eval_main, argv)
    captured = capsys.readouterr()
    err = captured.err
    assert code in (0, 1, 2), (argv, code, err)
    assert "Traceback" not in err + captured.out, (argv, err)
    errors = [line for line in err.splitlines() if line.startswith("bodyx-eval") and ": error: " in line]
    stage = "" if code == 0 or not errors else " at parse" if ": error: argument " in errors[0] else " later"
    event(f"{command}: exit {code}{stage}")   # --hypothesis-show-statistics: how far drawn argument lists got
    if command == "verify" and code == 1 and not errors:
        assert captured.out.splitlines()[-1].endswith(" problem(s)"), (argv, captured.out)
    elif code != 0:
        assert len(errors) == 1, (argv, err)
    return code


@pytest.fixture(scope="module")
def fuzz_out(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz-out")


def _fresh(root: Path, suffix: str = "") -> Path:
    return Path(tempfile.mkdtemp(dir=root)) / f"out{suffix}"


@pytest.mark.parametrize("command", ["verify", "ablate", "dense"])
@settings(max_examples=FUZZ_EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_each_eval_command_on_typed_hostile_flags(places, fuzz_out, capsys, command, data):
    paths = st.sampled_from(sorted(places)).map(lambda k: str(places[k])) | st.just(str(places["dir"] / BAD_UTF8))
    tiny = str(places["dataset"])
    datasets = data.draw(st.just([tiny]) | st.lists(paths | st.just(tiny), min_size=0 if command != "verify" else 1,
                                                    max_size=1 if command == "verify" else 2))
    argv = [command, *datasets, *_drawn_options(data, command, paths)]
    if command != "verify":
        out = _fresh(fuzz_out)
        argv += ["--out", data.draw(paths | st.just(""))]   # a drawn --out: parsed and checked, then replaced
        argv += ["--out", str(out), "--max-frames", "5", "--workers", "1"]
        argv += ["--figures", "none"] if command == "ablate" else ["--no-figures"]
    _accepted_or_one_line(command, argv, capsys)


DESTINATIONS = [
    ["--out", "{out}"], ["--save", "{out}"], ["--headless", "--out", "{out}"],
    ["--out", "{out}", "--save", "{out}"], ["--out", "{out}", "--connect"], ["--save", "{out}", "--serve"],
    ["--serve", "--spawn"], ["--stdout", "--connect"], ["--url", "rerun+http://127.0.0.1:9/proxy"], ["--headless"],
    ["--out", "{bad}"], ["--out", ""], ["--out", "{file}"], ["--out", "{under_file}"],
]  # fmt: skip
"""view's destinations: a file, or a combination refused before anything is read (a
live viewer, `--serve`'s endless serving or `--stdout`'s bytes have no place in a test)."""


@settings(max_examples=FUZZ_EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_view_on_typed_hostile_flags_writes_a_recording_or_nothing(places, fuzz_out, capsys, data):
    paths = st.sampled_from(sorted(places)).map(lambda k: str(places[k])) | st.just(str(places["dir"] / BAD_UTF8))
    dataset = data.draw(st.just(str(places["dataset"])) | paths)
    out = _fresh(fuzz_out, ".rrd")
    spots = {"out": str(out), "bad": str(out.parent / f"{BAD_UTF8}.rrd"), "file": str(places["file"]),
             "under_file": str(places["unwritable"]) + ".rrd"}
    destination = [part.format(**spots) for part in data.draw(st.just(DESTINATIONS[0]) | st.sampled_from(DESTINATIONS))]
    argv = ["view", dataset, *_drawn_options(data, "view", paths), *destination, "--max-frames", "2"]
    code = _accepted_or_one_line("view", argv, capsys)
    if code == 0:
        assert out.is_file(), argv
        assert sum(1 for _ in rc.RrdReader(out).store().stream()) > 0   # a recording rerun reads back
    assert sorted(p.name for p in out.parent.iterdir()) == (["out.rrd"] if code == 0 else []), argv
