"""The generator config's typed boundary (bodyx/schema/config.py, generate/config.py,
generate/cli.py): the same bytes as the dataclass code it replaced, every probe defect
refused in one line, and a fuzz that finds no exception but a ConfigError."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bodyx.errors import InputError
from bodyx.schema.config import INT64_MAX
from conftest import ROOT
from generate.cli import build_parser, config_from_args, main
from generate.config import PRESETS, ConfigError, GeneratorConfig, build_config, flatten, to_dict, valid_keys
from generate.manifest import config_hash

FIXTURE = json.loads((ROOT / "tests" / "data" / "config_dicts.json").read_text())
FUZZ = int(os.environ.get("BODYX_FUZZ_EXAMPLES", "25"))


# ------------------------------------------------------------------ identity
def _mix(name: str) -> tuple[dict, dict, dict]:
    """A fixture mix as (file values, typed overrides, --set strings): the fixture script
    gave `--set` strings as overrides, which the dataclass code parsed the same way."""
    file_values, overrides = {n: (f, o) for n, f, o in FIXTURE["mixes"]}[name]
    typed = {k: v for k, v in overrides.items() if not isinstance(v, str) or k == "renderer"}
    return file_values, typed, {k: v for k, v in overrides.items() if k not in typed}


@pytest.mark.parametrize("case", sorted(FIXTURE["dumps"]))
def test_to_dict_is_byte_identical_to_the_dataclass_code(case):
    """`config_sha256` and the sweep store's address hash these bytes: any change would
    orphan every dataset and every stored sweep point."""
    preset, name, *order = case.split("/")
    if order:   # unsorted: the manifest writes the config in field order
        got = json.dumps(to_dict(build_config(preset)))
    else:
        got = json.dumps(to_dict(build_config(preset, *_mix(name))), sort_keys=True)
    assert got == FIXTURE["dumps"][case]


def test_every_preset_is_in_the_fixture():
    assert {c.split("/")[0] for c in FIXTURE["dumps"]} == set(PRESETS)


MANIFESTS = sorted((ROOT / "datasets").glob("*/manifest.json"))


@pytest.mark.skipif(not (ROOT / "datasets" / "paper-seed0" / "manifest.json").is_file(),
                    reason="datasets/paper-seed0 not generated here")
@pytest.mark.parametrize("manifest", MANIFESTS, ids=[m.parent.name for m in MANIFESTS])
def test_every_dataset_here_resolves_to_its_recorded_config_sha256(manifest):
    """A finished dataset's recorded config, resolved by today's code, hashes to the
    `config_sha256` it was written with (what `--resume` and `bodyx-sweep --adopt` compare)."""
    m = json.loads(manifest.read_text())
    values = flatten(dict(m["config"]))
    cfg = build_config(values.pop("preset"), overrides=values)
    assert to_dict(cfg) == m["config"]
    assert config_hash(cfg) == m["config_sha256"]


def test_a_config_is_a_frozen_value_with_tuples():
    """Tuples stay tuples for the code that indexes them; a checked config cannot be
    changed afterwards (its hash names the dataset it makes)."""
    cfg = build_config("paper", overrides={"robot.pan_range": [-0.5, 0.5]})
    assert cfg.robot.pan_range == (-0.5, 0.5) and cfg.robot.pan_range[0] == -0.5
    assert isinstance(cfg.formats, tuple) and isinstance(cfg.world.room_size, tuple)
    with pytest.raises(Exception, match="frozen"):
        cfg.camera.width = 10   # type: ignore[misc]


# ------------------------------------------------------------------ the CLI boundary
def _one_line(argv: list[str], capsys) -> str:
    """Run the generator in-process; it must refuse with exit 2 and one stderr line."""
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("bodyx-generate: error: "), lines
    return lines[0]


def _toml(tmp_path: Path, text: str) -> str:
    path = tmp_path / "c.toml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("how", ["flag", "set", "toml"])
@pytest.mark.parametrize("seed", [-1, 2**32])
def test_a_seed_outside_0_to_2_32_is_refused(how, seed, tmp_path, capsys):
    out = tmp_path / "never"
    extra = {"flag": [f"--seed={seed}"], "set": ["--set", f"seed={seed}"],
             "toml": ["--config", _toml(tmp_path, f"seed = {seed}\n")]}[how]
    line = _one_line(["--preset", "tiny", "--out", str(out), *extra], capsys)
    assert "seed" in line and "0..4294967295" in line and str(seed) in line
    assert not out.exists()
    assert build_config("tiny", overrides={"seed": 2**32 - 1}).seed == 2**32 - 1   # the edge itself is a seed


@pytest.mark.parametrize("resume", [False, True])
@pytest.mark.parametrize("period", ["5e18", "5000000000000000000"])
def test_a_last_timestamp_beyond_int64_is_one_line(period, resume, tmp_path, capsys):
    """t_ns = frame x frame_period_ns: 5e18 ns overflowed int64 at frame 2 with a
    traceback (also on --resume). The whole run's span must fit int64."""
    out = tmp_path / "never"
    line = _one_line(["--preset", "tiny", "--out", str(out), "--set", f"frame_period_ns={period}",
                      *(["--resume"] if resume else [])], capsys)
    assert "frame_period_ns" in line and "int64" in line
    assert not out.exists()


def test_the_int64_bound_is_the_last_timestamp():
    frames = 3 * 40   # tiny: 3 episodes x 40 frames
    edge = INT64_MAX // frames
    assert build_config("tiny", overrides={"frame_period_ns": edge}).frame_period_ns == edge
    with pytest.raises(ConfigError, match="frame_period_ns"):
        build_config("tiny", overrides={"frame_period_ns": edge + 1})


@pytest.mark.parametrize("extra", [["--set", "preset=bogus"], ["--set", "preset=static"], "toml"])
def test_preset_is_not_a_config_key(extra, tmp_path, capsys):
    """`--set preset=static` used to change the recorded label without applying the
    preset, and `preset=bogus` was accepted: the label must name what was applied."""
    if extra == "toml":
        extra = ["--config", _toml(tmp_path, 'preset = "static"\n')]
    line = _one_line(["--out", str(tmp_path / "never"), *extra], capsys)
    assert "'preset'" in line and "--preset NAME" in line


def test_the_order_is_preset_file_flags_set(tmp_path):
    """README and --help: preset < --config file < flags < --set (later wins)."""
    config = _toml(tmp_path, "episodes = 3\nframes_per_episode = 7\n[world]\nn_objects = 4\n")

    def cfg(*argv: str) -> GeneratorConfig:
        return config_from_args(build_parser().parse_args(["--preset", "tiny", "--out", "o", *argv]))

    assert cfg().episodes == 3 and cfg().world.n_objects == 10                       # the preset
    assert cfg("--config", config).world.n_objects == 4                               # file over preset
    assert cfg("--config", config, "--episodes", "1").episodes == 1                   # flag over file
    assert cfg("--config", config, "--set", "episodes=2", "--episodes", "1").episodes == 2   # --set last
    assert cfg("--set", "camera.width=64", "--width", "48").camera.width == 64
    assert cfg("--set", "frames_per_episode=9", "--config", config).frames_per_episode == 9
    assert "--preset < --config FILE < the flags above < --set" in " ".join(build_parser().format_help().split())


@pytest.mark.parametrize("text, expect", [
    ("[camera.width]\n", "'camera.width': expected an integer, got a table"),
    ("[camera.width]\na = 1\n", "'camera.width': expected an integer, got a table"),
    ("[[camera.width]]\n", "'camera.width': expected an integer"),
    ("camera = 5\n", "'camera' is a section"),
    ("[[camera]]\nwidth = 48\n", "'camera' is a section"),
    ("robot = [1, 2]\n", "'robot' is a section"),
    ("nope = 1\n", "unknown config key 'nope'"),
    ("[world]\nnobjects = 1\n", "did you mean 'world.n_objects'"),
    ("[nope]\nx = 1\n", "unknown config key 'nope'"),
    ("[nope.deeper]\nx = 1\n", "unknown config key 'nope'"),
    ("[world.static]\nx = 1\n", "'world.static': expected true/false, got a table"),
    ('seed = "3"\n', "'seed': expected an integer, got '3'"),
    ("episodes = true\n", "'episodes': expected an integer, got True"),
    ("[camera]\nwidth = 2.5\n", "'camera.width': expected an integer, got 2.5"),
    ("[world]\nlight_change = 1\n", "'world.light_change': expected true/false, got 1"),
    ("[robot]\npan_range = [0.5]\n", "'robot.pan_range': expected a list of 2 numbers"),
    ("[robot]\nlattice = [6, 4.5]\n", "'robot.lattice': expected a list of 2 integers"),
    ("[robot]\npan_range = {lo = 1, hi = 2}\n", "'robot.pan_range': expected a list of 2 numbers"),
    ("formats = [1]\n", "'formats': expected a list of strings"),
    ("[camera]\nnear = 5.0\nfar = 1.0\n", "'camera.far': expected 0 < near < far"),
    ("[world]\nroom_size = [3.0, 3.0]\n", "'world.base_travel'"),
])
def test_a_bad_config_file_is_one_line_naming_the_key(text, expect, tmp_path, capsys):
    out = tmp_path / "never"
    config = _toml(tmp_path, text)
    line = _one_line(["--out", str(out), "--config", config], capsys)
    assert expect in line, line
    if "key '" in expect and "expected" not in expect:   # a key no value can fix: the file is named too
        assert f"config file '{config}'" in line
    assert not out.exists()


@pytest.mark.parametrize("flag, value", [
    ("--episodes", "0"), ("--episodes", "100001"), ("--episodes", "x"), ("--frames-per-episode", "0"),
    ("--frames-per-episode", "1000001"), ("--width", "4097"), ("--width", "15"), ("--height", "abc"),
    ("--workers", "0"), ("--workers", "257"), ("--seed", "1.5"), ("--seed", ""),
])
def test_flags_are_typed_at_parse_time(flag, value, tmp_path, capsys):
    """Refused by argparse itself (`argument --flag: ...`), before the config is built."""
    line = _one_line(["--out", str(tmp_path / "never"), f"{flag}={value}"], capsys)
    assert f"argument {flag}: expected" in line, line


def test_flag_ranges_are_the_schemas():
    """One source of a range: each flag's bounds are read from the schema field."""
    help_of = {a.dest: a.type for a in build_parser()._actions}
    for dest, key, lo, hi in [("episodes", "episodes", 1, 100_000), ("width", "camera.width", 16, 4096),
                              ("frames_per_episode", "frames_per_episode", 1, 1_000_000)]:
        assert help_of[dest](str(lo)) == lo and help_of[dest](str(hi)) == hi
        for bad in (lo - 1, hi + 1):
            with pytest.raises(Exception, match=f"{lo}..{hi}"):
                help_of[dest](str(bad))
            with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
                build_config("tiny", overrides={key: bad})


@pytest.mark.parametrize("out", ["", os.fsdecode(b"bad-\xff-name")])
def test_out_must_be_a_non_empty_utf8_path(out, tmp_path, capsys):
    line = _one_line(["--out", out], capsys)
    assert "argument --out" in line


def test_a_non_utf8_out_from_a_real_argv_is_one_line(tmp_path):
    """The bytes arrive as a real argv (surrogate escapes in Python): printed escaped."""
    proc = subprocess.run([sys.executable, "-m", "generate.cli", "--out", os.fsencode(tmp_path) + b"/bad-\xff"],
                          cwd=ROOT, capture_output=True)
    err = proc.stderr.decode("utf-8")   # the line itself is valid UTF-8 (backslash escapes)
    assert proc.returncode == 2 and len(err.strip().splitlines()) == 1, err
    assert "argument --out" in err and "\\udcff" in err and "Traceback" not in err
    assert not any(p.name.startswith("bad-") for p in tmp_path.iterdir())


# ------------------------------------------------------------------ fuzz
KEYS = st.one_of(st.sampled_from([*valid_keys(), "preset", "", "world", "camera", "camera.width.x", "nope",
                                  "world.nope", "world.static.x", ".", "a..b", "robot.", " seed"]),
                 st.text(max_size=10))
VALUES = st.one_of(
    st.sampled_from(["", "0", "-1", "1", "2.5", "1e309", "5e18", "inf", "-inf", "nan", "true", "false", "x",
                     '"x"', "1,2", "-0.5,0.5", "[1, 2]", "[1, 2, 3, 4]", "[]", "[[1]]", "{}", "{a = 1}",
                     "parquet,parquet", "parquet,mcap", "lattice", "egl", "1\nseed = 5", "[1,", "\x00",
                     "4294967296", "9223372036854775808", "[0.6, 1e300]", os.fsdecode(b"\xff")]),
    st.text(max_size=12),
    st.integers(-10**20, 10**20).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
)


def _toml_line(key: str, value: str) -> str:
    """`key = value` as TOML text: the key quoted when it is not a bare dotted key."""
    bare = key and all(part and part.replace("_", "a").replace("-", "a").isalnum() and part.isascii()
                       for part in key.split("."))
    return f"{key if bare else json.dumps(key)} = {value}\n"


@settings(max_examples=FUZZ, deadline=None)
@given(pairs=st.lists(st.tuples(KEYS, VALUES), max_size=5), preset=st.sampled_from([*PRESETS, "nope"]))
def test_fuzz_set_values_give_a_config_or_an_input_error(pairs, preset):
    argv = ["--preset", preset, "--out", "o", *[x for k, v in pairs for x in ("--set", f"{k}={v}")]]
    try:
        cfg = config_from_args(build_parser().parse_args(argv))
    except InputError:
        return
    assert isinstance(cfg, GeneratorConfig)
    assert json.loads(json.dumps(to_dict(cfg), allow_nan=False)) == to_dict(cfg)   # strict JSON, finite


@settings(max_examples=FUZZ, deadline=None)
@given(pairs=st.lists(st.tuples(KEYS, VALUES), max_size=5), sections=st.booleans())
def test_fuzz_config_files_give_a_config_or_an_input_error(pairs, sections):
    if sections:   # the same keys, as TOML tables
        text = "".join(_toml_line(k.rpartition(".")[2], v) if "." not in k
                       else f"[{k.rpartition('.')[0]}]\n" + _toml_line(k.rpartition(".")[2], v) for k, v in pairs)
    else:
        text = "".join(_toml_line(k, v) for k, v in pairs)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "c.toml"
        path.write_text(text, encoding="utf-8", errors="surrogateescape")
        try:
            cfg = config_from_args(build_parser().parse_args(["--preset", "tiny", "--out", "o", "--config", str(path)]))
        except InputError:
            return
    assert isinstance(cfg, GeneratorConfig)


@settings(max_examples=FUZZ, deadline=None)
@given(pairs=st.lists(st.tuples(KEYS, VALUES), max_size=4))
def test_fuzz_main_exits_0_1_or_2_without_a_traceback(pairs):
    """The whole command, in-process: output under a file, so a valid config is refused
    at its output before anything renders."""
    with tempfile.TemporaryDirectory() as tmp:
        blocker = Path(tmp) / "a-file"
        blocker.write_text("x")
        argv = ["--preset", "tiny", "--quiet", "--out", str(blocker / "out"),
                *[x for k, v in pairs for x in ("--set", f"{k}={v}")]]
        assert main(argv) in (0, 1, 2)


STORE = ROOT / "datasets" / "store"


@pytest.mark.skipif(not STORE.is_dir(), reason="no sweep store here")
def test_every_store_entry_is_still_at_its_address():
    """The sweep store is keyed by the config's hash: each stored dataset, resolved from
    its manifest by today's code, names the directory it is stored under."""
    from bodyx_sweep.store import dataset_name, manifest_config

    entries = [d for d in sorted(STORE.iterdir()) if (d / "manifest.json").is_file()]
    if not entries:
        pytest.skip("the store holds no finished dataset")
    assert [dataset_name(manifest_config(d)) for d in entries] == [d.name for d in entries]
