"""The sweep spec's typed boundary (bodyx.schema.spec, bodyx_sweep.spec.check_plan) and the
bodyx-sweep command's: a bad spec, a setting a point's data cannot take, a plan too large,
an unreachable scheduler or a failing disk is one line with its exit code (2 for input, 1
for the machine), no traceback, and nothing created; the committed specs expand to the
same points as before the schema; and a hypothesis fuzz of spec files."""
from __future__ import annotations

import importlib.util
import json
import math
import os
import resource
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from bodyx.schema.spec import MAX_POINTS, MAX_SEEDS
from bodyx_eval.dataset import Dataset
from bodyx_eval.quantizer import detect_varying
from bodyx_sweep.cli import main as sweep_main
from bodyx_sweep.spec import (EVALUATOR_AXES, EVALUATOR_FIXED, MAX_DATASETS, MAX_SCORES, TOP_LEVEL, SpecError,
                              load_spec, parse_spec, varying_joints)
from bodyx_sweep.variance_split import main as split_main
from generate.config import build_config, valid_keys
from tests.conftest import ROOT, generate_dataset

FUZZ_EXAMPLES = int(os.environ.get("BODYX_FUZZ_EXAMPLES", "25"))


def refused(tmp_path: Path, capsys, text: str, *extra: str, code: int = 2, name: str = "bad.toml",
            spec_named: bool = True) -> str:
    """Run bodyx-sweep in-process on a spec `text`; assert the exit code, one line on stderr
    naming the spec file (for a spec's errors), and that neither --out nor the store exists."""
    spec = tmp_path / name
    spec.write_text(text)
    out, store = tmp_path / "out", tmp_path / "store"
    rc = sweep_main([str(spec), "--out", str(out), "--datasets", str(store), "--quiet", *(extra or ("--serial",))])
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == code, err
    assert len(lines) == 1 and lines[0].startswith("bodyx-sweep: error: "), lines
    assert "Traceback" not in err
    if spec_named:
        assert name in lines[0], lines
    assert not out.exists() and not store.exists()
    return lines[0]


# ------------------------------------------------------------------ the committed specs
def _capture_module():
    path = ROOT / "scripts" / "capture_spec_points.py"
    module_spec = importlib.util.spec_from_file_location("capture_spec_points", path)
    module = importlib.util.module_from_spec(module_spec)
    module_spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("name", sorted(p.name for p in (ROOT / "sweeps").glob("*.toml")))
def test_each_committed_spec_gives_the_points_captured_before_the_schema(name):
    """tests/data/sweep_points.json was written by scripts/capture_spec_points.py from the
    hand-written parser: labels, axis values (as repr, so 16 stays apart from 16.0), the
    evaluator settings of each point and its dataset's address."""
    captured = json.loads((ROOT / "tests" / "data" / "sweep_points.json").read_text())
    assert name in captured
    assert _capture_module().describe(ROOT / "sweeps" / name) == captured[name]


def test_every_committed_spec_was_captured():
    captured = json.loads((ROOT / "tests" / "data" / "sweep_points.json").read_text())
    assert sorted(captured) == sorted(p.name for p in (ROOT / "sweeps").glob("*.toml"))


# ------------------------------------------------------------------ tables where values go
@pytest.mark.parametrize("text, key", [
    ('[axes]\n"robot.lattice" = [{a = 1}]', "axes.robot.lattice"),
    ('[axes]\n"robot.lattice" = [[{a = 1}]]', "axes.robot.lattice"),
    ('[set]\n"robot.lattice" = [{a = 1}, {b = 2}]', "set.robot.lattice"),
    ('[[set.list]]\na = 1', "set.list"),
    ('[evaluate]\ngrid_bins = [{a = 1}]', "evaluate.grid_bins"),
    ('[evaluate]\ncentre = {a = 1}', "evaluate.centre"),
    ('[evaluate]\nsubsets = [{a = 1}]', "evaluate.subsets[0]"),
    ('seeds = {a = 1}', "seeds"),
    ('evaluate = 3', "evaluate"),
])
def test_a_table_where_a_value_goes_is_one_line_naming_the_key(tmp_path, capsys, text, key):
    line = refused(tmp_path, capsys, f'preset = "tiny"\n{text}\n')
    assert f"{key}:" in line, line


def test_a_date_or_a_non_finite_number_is_no_generator_value(tmp_path, capsys):
    assert "set.world.room_height: expected a finite number" in refused(
        tmp_path, capsys, 'preset = "tiny"\n[set]\n"world.room_height" = nan\n')
    assert "axes.world.room_height:" in refused(
        tmp_path, capsys, 'preset = "tiny"\n[axes]\n"world.room_height" = [1979-05-27]\n')


def test_an_unknown_key_lists_the_valid_ones(tmp_path, capsys):
    line = refused(tmp_path, capsys, 'preset = "tiny"\n[evaluate]\nclasifiers = ["paper"]\n')
    assert "evaluate.clasifiers: unknown key" in line and "classifiers" in line.split("unknown key")[1]
    line = refused(tmp_path, capsys, 'preset = "tiny"\nseed = 3\n')
    assert "seed: unknown key; valid top-level keys: " + ", ".join(TOP_LEVEL) in line


# ------------------------------------------------------------------ sizes
@pytest.mark.parametrize("text, words", [
    ("seeds = -1", f"1..{MAX_SEEDS}"),
    ("seeds = 0", f"1..{MAX_SEEDS}"),
    ("seeds = 100000000", f"1..{MAX_SEEDS}"),
    (f"seeds = {2**64}", f"1..{MAX_SEEDS}"),
    (f"seeds = [0, {2**32}]", "0..4294967295"),
    ("seeds = [-1]", "0..4294967295"),
    ("seeds = []", "non-empty"),
    ("seeds = true", f"1..{MAX_SEEDS}"),
    (f"seeds = [{', '.join(map(str, range(MAX_SEEDS + 1)))}]", f"at most {MAX_SEEDS}"),
])
def test_seeds_outside_their_limits_are_refused_at_once(tmp_path, capsys, text, words):
    """`seeds = 100000000` used to be planned dataset by dataset (past 60 s with
    --only-existing); a seed >= 2**32 reached numpy. Now each is one line, at once."""
    start = time.monotonic()
    line = refused(tmp_path, capsys, f'preset = "tiny"\n{text}\n', "--serial", "--only-existing")
    assert words in line and "seeds:" in line, line
    assert time.monotonic() - start < 10


def test_a_plan_too_large_is_refused_naming_its_limit(tmp_path, capsys):
    """Counted from the axes before any point is made: points, datasets, score tasks."""
    values = ", ".join(str(i) for i in range(101))
    line = refused(tmp_path, capsys, f'preset = "tiny"\n[axes]\na = [{values}]\nb = [{values}]\n')
    assert f"{101 * 101 * 3} points" in line and f"at most {MAX_POINTS}" in line, line
    line = refused(tmp_path, capsys, f'preset = "tiny"\nseeds = {MAX_SEEDS}\n[axes]\n"texture.saturation" = [0.1, 0.2]\n')
    assert f"{2 * MAX_SEEDS} datasets; at most {MAX_DATASETS}" in line, line
    line = refused(tmp_path, capsys, f'preset = "tiny"\nseeds = {MAX_SEEDS}\n[evaluate]\n'
                                     f'failure_policy = ["zero", "exclude", "random", "random@8", "random@16", '
                                     f'"random@24", "random@32", "random@48", "random@64", "random@96", "random@4"]\n')
    assert f"{11 * MAX_SEEDS} score tasks; at most {MAX_SCORES}" in line, line
    assert 11 * MAX_SEEDS > MAX_SCORES >= MAX_SEEDS * 3


def test_an_axis_longer_than_the_limit_is_refused(tmp_path, capsys):
    values = ", ".join(str(i) for i in range(MAX_POINTS + 1))
    line = refused(tmp_path, capsys, f'preset = "tiny"\n[axes]\n"texture.saturation" = [{values}]\n')
    assert f"axes.texture.saturation: {MAX_POINTS + 1} values; at most {MAX_POINTS}" in line, line


def test_a_plan_at_the_limits_loads_in_seconds(tmp_path):
    """The largest plan the limits allow is listed (not run) quickly: 10,000 seeds."""
    spec = tmp_path / "big.toml"
    spec.write_text(f'preset = "tiny"\nseeds = {MAX_SEEDS}\n')
    start = time.monotonic()
    loaded = load_spec(spec)
    assert len(loaded.seeds) == MAX_SEEDS and time.monotonic() - start < 10


# ------------------------------------------------------------------ settings the data cannot take
def test_first_k_episodes_beyond_the_datasets_are_refused_before_any_render(tmp_path, capsys):
    """`episodes = [3, 5]` on the 3-episode tiny preset used to render both datasets and
    fail at the table; now it is refused before the plan, with no --only-existing: a
    render would have created the store."""
    line = refused(tmp_path, capsys, 'preset = "tiny"\n[evaluate]\nepisodes = [3, 5]\n')
    assert "evaluate.episodes" in line and "episodes=5" in line and "have 3" in line, line


def test_every_point_is_checked_not_only_the_first(tmp_path, capsys):
    """12 episodes suit `paper` but not `tiny`'s 3: the point that fails is named."""
    line = refused(tmp_path, capsys, '[axes]\npreset = ["paper", "tiny"]\n[evaluate]\nepisodes = 12\n')
    assert "preset=tiny" in line and "evaluate.episodes" in line, line


@pytest.mark.parametrize("text, joints", [
    ('preset = "tiny"\n[evaluate]\ngrid_bins = [[4, 3, 2]]', 2),
    ('preset = "tiny"\n[evaluate]\ngrid_bins = [[4]]', 2),
    ('preset = "moving-arm"\n[evaluate]\ngrid_bins = [[12, 12]]', 6),
    ('preset = "tiny"\n[set]\n"robot.postures" = "lattice"\n"robot.lattice" = [1, 3]\n'
     '[evaluate]\ngrid_bins = [[1, 3]]', 1),
])
def test_a_grid_of_the_wrong_dimension_is_refused_before_any_render(tmp_path, capsys, text, joints):
    line = refused(tmp_path, capsys, text + "\n")
    assert "evaluate.grid_bins" in line and f"but {joints} joints vary" in line, line


def test_a_grid_of_the_right_dimension_is_accepted(tmp_path):
    for text in ('preset = "moving-arm"\n[evaluate]\ngrid_bins = [[12, 12, 2, 2, 2, 2], 12]',
                 'preset = "tiny"\n[set]\n"robot.postures" = "lattice"\n"robot.lattice" = [1, 3]\n'
                 '[evaluate]\ngrid_bins = [[3]]'):
        (tmp_path / "ok.toml").write_text(text + "\n")
        load_spec(tmp_path / "ok.toml")


@pytest.mark.parametrize("overrides", [
    {"robot.arm_moves": True},
    {"robot.postures": "lattice", "robot.lattice": [1, 3]},
])
@pytest.mark.integration   # a whole command end to end
def test_the_varying_joints_the_plan_expects_are_those_the_quantizer_finds(tmp_path, overrides):
    """The rule `check_plan` refuses a grid by, against a dataset rendered for real."""
    out = tmp_path / "d"
    generate_dataset("--preset", "tiny", "--seed", "0", "--episodes", "1", "--set", "frames_per_episode=12",
                 *(x for k, v in overrides.items()
                   for x in ("--set", f"{k}={v if isinstance(v, str) else json.dumps(v)}")), "--out", str(out))
    cfg = build_config("tiny", overrides={**overrides, "episodes": 1, "frames_per_episode": 12})
    assert len(detect_varying(Dataset.open(out).joints())) == varying_joints(cfg)


@pytest.mark.parametrize("text, words", [
    ('preset = "tiny"\n[evaluate]\ncentre = 64', "evaluate.centre = 64 on a 96x72 image"),
    ('preset = "tiny"\n[set]\n"camera.width" = 16\n"camera.height" = 16\n[evaluate]\ncentre = 32',
     "evaluate.centre = 32 on a 16x16 image"),
    ('preset = "tiny"\n[evaluate]\ncentre = 7', "centre: expected an even number"),
    ('preset = "tiny"\n[evaluate]\nattributes = ["luminance"]', "subset"),
    ('preset = "tiny"\n[evaluate]\nattributes = ["luminance", "nose"]', "nose"),
    ('preset = "tiny"\n[evaluate]\nnormalization = ["minmax", "sideways"]', "evaluate.normalization"),
    ('preset = "tiny"\n[evaluate]\nclassifiers = []', "evaluate.classifiers"),
    ('preset = "tiny"\n[evaluate]\nseed = 4294967296', "evaluate.seed"),
    ('preset = "tiny"\n[evaluate]\nmin_valid = 0', "evaluate.min_valid"),
])
def test_evaluator_settings_are_checked_against_the_plan(tmp_path, capsys, text, words):
    line = refused(tmp_path, capsys, text + "\n")
    assert words in line, line


def test_parse_spec_refuses_with_spec_error_naming_the_point():
    with pytest.raises(SpecError, match="episodes=4"):
        parse_spec({"preset": "tiny", "evaluate": {"episodes": [2, 4]}})


# ------------------------------------------------------------------ the command's boundary
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_scheduler_is_one_line_exit_1_within_seconds(tmp_path, capsys):
    """Nothing listens: Dask's own connect gave a traceback after 30 s."""
    (tmp_path / "ok.toml").write_text('preset = "tiny"\n')
    start = time.monotonic()
    rc = sweep_main([str(tmp_path / "ok.toml"), "--out", str(tmp_path / "out"), "--datasets",
                     str(tmp_path / "store"), "--scheduler", f"tcp://127.0.0.1:{_free_port()}", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 1 and time.monotonic() - start < 10, err
    assert err.count("\n") == 1 and "cannot reach the Dask scheduler" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists() and not (tmp_path / "store").exists()


@pytest.mark.parametrize("argv, words", [
    (["--scheduler", "foo"], "--scheduler"),
    (["--scheduler", "udp://h:1"], "--scheduler"),
    (["--scheduler", "tcp://h:99999"], "--scheduler"),
    (["--workers", "0"], "--workers"),
    (["--workers", "x"], "--workers"),
    (["--out", ""], "--out"),
    (["--datasets", "a\udcffb"], "--datasets"),
])
def test_bad_arguments_are_usage_errors_before_anything(tmp_path, capsys, argv, words):
    (tmp_path / "ok.toml").write_text('preset = "tiny"\n')
    rc = sweep_main([str(tmp_path / "ok.toml"), "--out", str(tmp_path / "out"), *argv])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and words in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_an_out_under_a_file_is_refused_before_the_plan(tmp_path, capsys):
    (tmp_path / "a-file").write_text("x")
    (tmp_path / "ok.toml").write_text('preset = "tiny"\n')
    rc = sweep_main([str(tmp_path / "ok.toml"), "--out", str(tmp_path / "a-file" / "out"), "--serial", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "is not a directory" in err


def test_a_failing_disk_is_one_line_exit_1(tmp_path):
    """A real write failure (RLIMIT_FSIZE = 0: every write of a byte fails, EFBIG) while the
    report is written: the machine's fault, exit 1, one line, no traceback."""
    (tmp_path / "ok.toml").write_text('preset = "tiny"\n')

    def no_file_may_grow() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (0, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))

    proc = subprocess.run([sys.executable, "-m", "bodyx_sweep.cli", str(tmp_path / "ok.toml"), "--out",
                           str(tmp_path / "out"), "--datasets", str(tmp_path / "store"), "--serial", "--only-existing",
                           "--quiet"], capture_output=True, text=True, cwd=ROOT, preexec_fn=no_file_may_grow,
                          env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"})
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert "Traceback" not in proc.stderr and lines[-1].startswith("bodyx-sweep: error: ") \
        and "File too large" in lines[-1], lines


def test_variance_split_refuses_a_bad_spec_in_one_line(tmp_path, capsys):
    (tmp_path / "bad.toml").write_text('preset = "tiny"\n[axes]\nx = [{a = 1}]\n')
    assert split_main([str(tmp_path / "bad.toml"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("variance_split: error: ") and "axes.x" in err
    assert split_main(["", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "spec" in err and "empty" in err


# ------------------------------------------------------------------ fuzz
def toml_value(value) -> str:
    """A value as TOML (inline tables for dicts), enough for what the strategies draw."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(v)}" for k, v in value.items()) + "}"
    return str(value)   # a date literal, drawn as text already


SCALARS = st.one_of(
    st.integers(-3, 70), st.integers(-2**70, 2**70), st.sampled_from([2**32, 2**32 - 1, 10**8, 0, -1]),
    st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
    st.text(st.characters(exclude_categories=("Cs",)), max_size=8),
    st.sampled_from(["paper", "tiny", "lattice", "zero", "random@8", "random@0", "minmax", "disparity",
                     "luminance", "chance", "paper-160", "moving-arm"]),
)
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=5), inner, max_size=3)), max_leaves=8)
GENERATOR_KEYS = [k for k in valid_keys() if k not in ("seed", "renderer", "formats")] + ["seed", "preset"]


def _section(keys: list[str]):
    key = st.one_of(st.sampled_from(keys), st.text(min_size=1, max_size=6))
    return st.dictionaries(key, VALUES, max_size=4)


COUNTS = st.one_of(st.integers(0, 6), st.lists(st.integers(0, 6), max_size=3))
PLAUSIBLE_EVALUATE = st.fixed_dictionaries({}, optional={   # near-valid values, so points reach check_plan
    "episodes": COUNTS,
    "grid_bins": st.one_of(COUNTS, st.lists(st.lists(st.integers(0, 6), max_size=4), max_size=2)),
    "centre": st.one_of(st.integers(0, 80), st.lists(st.integers(0, 80), max_size=2)),
    "failure_policy": st.lists(st.sampled_from(["zero", "exclude", "random", "random@8", "random@0"]), max_size=3),
    "attributes": st.lists(st.sampled_from(["disparity", "luminance", "chroma", "edge", "match_failure"]),
                           min_size=1, max_size=3, unique=True),
    "classifiers": st.lists(st.sampled_from(["paper", "chance", "lda-oracle"]), min_size=1, max_size=2, unique=True),
})
PLAUSIBLE_AXES = st.dictionaries(
    st.sampled_from(["texture.coarse_block_px", "camera.width", "episodes", "robot.arm_moves"]),
    st.lists(st.one_of(st.integers(1, 200), st.booleans()), min_size=1, max_size=3), max_size=2)
SPECS = st.fixed_dictionaries({}, optional={
    "preset": st.one_of(st.sampled_from(["tiny", "paper", "moving-arm", "nowhere"]), VALUES),
    "seeds": st.one_of(st.integers(-2, 3), st.lists(st.integers(-1, 2**33), max_size=3), VALUES),
    "set": st.one_of(_section(GENERATOR_KEYS), VALUES),
    "axes": st.one_of(PLAUSIBLE_AXES, st.dictionaries(st.sampled_from(GENERATOR_KEYS), st.lists(VALUES, max_size=3),
                                                      max_size=2), VALUES),
    "evaluate": st.one_of(PLAUSIBLE_EVALUATE, _section([*EVALUATOR_FIXED, *EVALUATOR_AXES]), VALUES),
    "bogus": VALUES,
})


@settings(max_examples=FUZZ_EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(spec=SPECS, date=st.booleans())
def test_fuzzed_specs_exit_0_1_or_2_without_a_traceback(capsys, spec, date):
    """Keys valid and not, values of every TOML type nested at will, huge integers, empty
    lists, non-finite floats, dates; a refusal creates neither --out nor the store. Run
    with --only-existing into an empty store, so a spec that is valid renders nothing."""
    text = "".join(f"{json.dumps(k)} = {toml_value(v)}\n" for k, v in spec.items())
    if date:
        text += '"evaluate" = {"seed" = 1979-05-27}\n' if "evaluate" not in spec else "when = 1979-05-27\n"
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / "spec.toml").write_text(text)
        rc = sweep_main([str(root / "spec.toml"), "--out", str(root / "out"), "--datasets", str(root / "store"),
                         "--only-existing", "--serial", "--quiet"])
        err = capsys.readouterr().err
        event(f"exit {rc}")
        assert rc in (0, 1, 2) and "Traceback" not in err, (text, err)
        if rc == 2:
            assert err.count("\n") == 1 and err.startswith("bodyx-sweep: error: "), (text, err)
            assert not (root / "out").exists() and not (root / "store").exists(), text


def test_a_grid_too_fine_for_64_bit_cell_ids_is_refused_before_any_render(tmp_path, capsys):
    """10**10 bins on each of 2 joints is 10**20 cells: numpy's ravel_multi_index raised a
    ValueError traceback at the first table, after the render."""
    line = refused(tmp_path, capsys, 'preset = "tiny"\n[evaluate]\ngrid_bins = 10000000000\n')
    assert "evaluate.grid_bins" in line and "64-bit" in line, line
    (tmp_path / "ok.toml").write_text('preset = "tiny"\n[evaluate]\ngrid_bins = 3000000000\n')
    load_spec(tmp_path / "ok.toml")   # 9e18 cells still fit, and the quantizer takes them


def test_a_bad_adopt_is_refused_before_any_dataset_is_linked(tmp_path, capsys, tiny_dataset):
    """The first --adopt is a real dataset, the second is not one: neither is linked, the
    store is not created."""
    (tmp_path / "not-a-dataset").mkdir()
    line = refused(tmp_path, capsys, 'preset = "tiny"\n', "--serial", "--only-existing", "--adopt",
                   str(tiny_dataset), str(tmp_path / "not-a-dataset"), spec_named=False)
    assert "--adopt" in line and "not-a-dataset" in line, line


@pytest.mark.parametrize("depth, words", [(17, "nest more than 16 deep"), (5000, "nested too deeply")])
def test_a_deeply_nested_value_is_one_line_not_a_recursion_error(tmp_path, capsys, depth, words):
    """5000 levels used to be a RecursionError traceback inside tomllib, 900 one inside
    the spec's own flattening."""
    line = refused(tmp_path, capsys, f'preset = "tiny"\n[set]\nx = {"[" * depth}1{"]" * depth}\n')
    assert words in line, line


def test_a_spec_that_is_not_a_regular_file_or_too_large_is_refused_without_reading_it(tmp_path, capsys):
    """/dev/zero and a FIFO no one writes to would be read forever."""
    os.mkfifo(tmp_path / "fifo.toml")
    for spec in ("/dev/zero", str(tmp_path / "fifo.toml")):
        rc = sweep_main([spec, "--out", str(tmp_path / "out"), "--serial", "--quiet"])
        err = capsys.readouterr().err
        assert rc == 2 and err.count("\n") == 1 and "not a regular file" in err and spec in err, err
    line = refused(tmp_path, capsys, 'preset = "tiny"\n' + "#" * (1 << 20) + "\n")
    assert "larger than 1048576 bytes" in line, line
