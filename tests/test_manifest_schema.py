"""The shared manifest schema (bodyx.schema.manifest): absurd values, a misplaced shard
and a record that disagrees with itself are one line naming the field, in `verify`,
`Dataset.open` and the generator's `--resume` alike; every real manifest still passes;
and a hypothesis fuzz of a real manifest lets no exception but InputError out of either
half."""
from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bodyx.errors import InputError
from bodyx.files import sha256_file
from bodyx.schema.manifest import Progress, record_problems, schema_major, schema_problems
from bodyx_eval.cli import main as eval_main
from bodyx_eval.dataset import Dataset
from bodyx_eval.errors import BodyxError
from bodyx_eval.verify import verify_dataset
from conftest import ROOT, edit_manifest
from generate.config import build_config
from generate.errors import ConfigError
from generate.manifest import PROGRESS
from generate.run import _kept_shards, check_output
from test_manifest import set_in

INF, NAN = math.inf, math.nan

# (field, hostile value, what the one line says after "<field>: ")
HOSTILE = [
    ("cameras.K[0][0]", NAN, "expected a finite number, got NaN"),
    ("cameras.K[1][1]", INF, "expected a finite number, got Infinity"),
    ("cameras.K[0][0]", 1e308, "expected a pinhole matrix"),
    ("cameras.K[0][1]", 0.5, "expected a pinhole matrix"),          # skew
    ("cameras.K[0][2]", 96.0, "cx in [0, width)"),                  # the tiny preset is 96 px wide
    ("cameras.K[2][2]", 2.0, "expected a pinhole matrix"),
    ("cameras.K[0][0]", -62.0, "expected a pinhole matrix"),
    ("cameras.baseline", INF, "expected a finite number, got Infinity"),
    ("cameras.baseline", 1e300, "expected less than or equal to 1"),
    ("cameras.baseline", 0.0, "expected greater than or equal to 0.005"),
    ("cameras.far", NAN, "expected a finite number, got NaN"),
    ("cameras.far", 0.01, "0 < near < far <= 65"),                  # nearer than near (0.05)
    ("cameras.far", 1e5, "expected less than or equal to 65"),
    ("cameras.fov_y_deg", 200.0, "expected less than or equal to 150"),
    ("cameras.width", 10**12, "expected less than or equal to 65535"),
    ("schema_version", "\u00b2.0", '"MAJOR.MINOR" in ASCII digits'),
    ("schema_version", "1.0\n", '"MAJOR.MINOR" in ASCII digits'),
    ("shards[0].format", "../x", "expected a shard format name"),
    ("shards[0].path", "frames/episode-000001.parquet", "expected 'frames/episode-000000.parquet'"),
    ("shards[0].path", "frames/./episode-000000.parquet", "expected 'frames/episode-000000.parquet'"),
    ("shards[0].format", "mcap", "expected 'mcap/episode-000000.mcap'"),
    ("shards[0].bytes", 2**60, "expected less than or equal to 9007199254740992"),
    ("shards[0].sha256", "ABC", "expected a sha256"),
    ("shards[0].rows", 41, "expected at most 40 (config.frames_per_episode)"),
    ("totals", "x", 'expected an object, got "x"'),
    ("totals.per_episode_body_at_centre", [1, 2], "expected an object, got [1, 2]"),
    ("totals.per_episode_body_at_centre", {"0": "x"}, "expected a valid integer"),
    ("totals.per_episode_body_at_centre", {"x": 1}, "keys must be episode numbers"),
    ("totals.body_at_centre_share", NAN, "expected a finite number"),
    ("pybullet", "x", 'expected an object, got "x"'),
    ("pybullet.renderer", 5, "expected a valid string, got 5"),
    ("config", "x", 'expected an object, got "x"'),
    ("config.episodes", 2, "expected 0..1 (config.episodes is 2), got 2"),   # shards[2] is episode 2
    ("seed", -1, "expected greater than or equal to 0"),
    ("generator", None, "expected an object, got null"),
    ("robot.parts", {"\u00b2": {"name": "a", "texture": "b"}}, "keys must be the positive mask values"),
]
IDS = [f"{f}={json.dumps(v, allow_nan=True)[:30]}" for f, v, _ in HOSTILE]


@pytest.mark.parametrize("field, value, says", HOSTILE, ids=IDS)
def test_a_hostile_value_is_one_line_naming_the_field_in_verify_and_open(copy, field, value, says):
    edit_manifest(copy, lambda m: set_in(m, field, value))   # json.dumps writes NaN/Infinity literally
    problems = verify_dataset(copy)
    hits = [p for p in problems if says in p]
    assert hits and all("\n" not in p for p in problems), problems
    named = field.split("[")[0].split(".")[0]
    assert any(named in p.split("manifest.json: ", 1)[1] for p in hits), problems
    with pytest.raises(BodyxError) as exc:
        Dataset.open(copy)
    assert "\n" not in str(exc.value) and str(copy / "manifest.json") in str(exc.value)


def test_the_superscript_version_is_one_line_and_exit_1_from_the_verify_cli(copy, capsys):
    """"².0" passed str.isdigit() and then int() raised: a ValueError traceback before."""
    edit_manifest(copy, lambda m: m.update(schema_version="\u00b2.0"))
    assert schema_major("\u00b2.0") is None and schema_major("1.0") == 1
    assert eval_main(["verify", str(copy), "--no-progress"]) == 1
    out = capsys.readouterr()
    assert "Traceback" not in out.err and '"MAJOR.MINOR"' in out.out


@pytest.mark.parametrize("text, says", [
    ("[" * 100_000 + "]" * 100_000, "not valid JSON (maximum recursion depth"),
    ('{"seed": ' + "1" * 5000 + "}", "not valid JSON (Exceeds the limit (4300 digits)"),
], ids=["nested-too-deeply", "a-5000-digit-integer"])
def test_a_manifest_json_cannot_parse_is_one_line_from_verify(copy, capsys, text, says):
    """json.loads raised RecursionError, or ValueError for an integer of more than 4300
    digits, which read_manifest let out as a traceback."""
    (copy / "manifest.json").write_text(text)
    assert eval_main(["verify", str(copy), "--no-progress"]) == 1
    out = capsys.readouterr()
    assert "Traceback" not in out.err and f"manifest.json: {says}" in out.out


def test_a_duplicated_shard_and_one_beyond_the_episodes_are_refused(copy):
    edit_manifest(copy, lambda m: m["shards"].append(dict(m["shards"][1])))
    assert any("shards[3]: episode 1 already has a parquet shard (shards[1])" in p for p in verify_dataset(copy))
    edit_manifest(copy, lambda m: m["shards"].pop())
    edit_manifest(copy, lambda m: m["shards"][2].update(episode=7, path="frames/episode-000007.parquet"))
    problems = verify_dataset(copy)
    assert any("shards[2].episode: expected 0..2 (totals.episodes is 3), got 7" in p for p in problems), problems


def test_every_missing_top_level_key_is_named_at_once(copy):
    edit_manifest(copy, lambda m: [m.pop(k) for k in ("totals", "config", "pybullet")])
    problems = verify_dataset(copy)
    assert problems[0].endswith("missing key(s) config, pybullet, totals"), problems
    assert not any(": missing" in p for p in problems[1:]), problems


def test_a_symlinked_shard_to_outside_is_refused_by_the_schema(copy, tmp_path):
    outside = tmp_path / "elsewhere.parquet"
    shutil.copy(copy / "frames" / "episode-000000.parquet", outside)
    (copy / "frames" / "episode-000000.parquet").unlink()
    os.symlink(outside, copy / "frames" / "episode-000000.parquet")
    manifest = json.loads((copy / "manifest.json").read_text())
    lines = schema_problems(manifest, copy, copy / "manifest.json")
    assert len(lines) == 1 and "shards[0].path" in lines[0] and "outside the dataset directory" in lines[0]


def test_real_manifests_pass_the_schema(tiny_dataset):
    """The tiny render, the committed datasets' manifests and every manifest.json under
    tests/ or reports/ (none is committed today: the loop then checks only the first two)."""
    found = [tiny_dataset / "manifest.json"]
    found += sorted((ROOT / "datasets").glob("*/manifest.json"))
    found += [p for sub in ("tests", "reports") for p in sorted((ROOT / sub).rglob("manifest.json"))]
    for path in found:
        assert record_problems(json.loads(path.read_text()), path.parent) == [], path
    assert verify_dataset(tiny_dataset) == []


def _progress(manifest: dict) -> dict:
    """The resume record the generator would have written for `manifest`'s episodes."""
    head = {k: v for k, v in manifest.items() if k not in ("shards", "totals")}
    hits = manifest["totals"]["per_episode_body_at_centre"]
    return {**head, "episodes": {str(s["episode"]): {"shards": [s], "frames": s["rows"],
                                                     "body_at_centre": hits[str(s["episode"])]}
                                 for s in manifest["shards"]}}


@pytest.mark.parametrize("change, says", [
    (lambda r: r["episodes"].update(x=r["episodes"]["0"]), "episodes: keys must be episode numbers"),
    (lambda r: r["episodes"]["1"]["shards"][0].update(episode=0, path="frames/episode-000000.parquet"),
     "episodes.1.shards[0].episode: expected 1 (the episode it is listed under), got 0"),
    (lambda r: r["episodes"]["0"].update(body_at_centre="3"), "episodes.0.body_at_centre: expected a valid integer"),
    (lambda r: r.pop("config_sha256"), "config_sha256: missing"),
    (lambda r: r["episodes"]["2"]["shards"][0].update(path="/etc/passwd"), "'/etc/passwd' is absolute"),
], ids=["key", "filed-under-another", "stat-type", "no-config-hash", "absolute"])
def test_the_resume_record_has_its_own_model(tiny_dataset, change, says):
    record = _progress(json.loads((tiny_dataset / "manifest.json").read_text()))
    Progress.model_validate(record)
    assert record_problems(record, tiny_dataset, "progress") == []
    change(record)
    lines = record_problems(record, tiny_dataset, "progress")
    assert lines and says in lines[0], lines


# ----------------------------------------------------------------------- the fuzz
def _paths(value, prefix=()) -> list[tuple]:
    """Every place in a JSON value, as key/index tuples (the value itself first)."""
    out = [prefix]
    if isinstance(value, dict):
        for k, v in value.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(value, list):
        for i, v in enumerate(value[:4]):   # a few list items: the rest are alike
            out += _paths(v, prefix + (i,))
    return out


JSON_VALUES = st.recursive(
    st.one_of(st.none(), st.booleans(), st.text(max_size=8), st.integers(-2**70, 2**70),
              st.floats(allow_nan=True, allow_infinity=True),
              st.sampled_from(["\u00b2.0", "1.0", "/etc/passwd", "../x", "frames/episode-000000.parquet", "", "\x00",
                               "parquet", 0, -1, 2**53 + 1, 1e308, 1e-320])),
    lambda inner: st.one_of(st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=4), inner, max_size=3)),
    max_leaves=6,
)


def _mutate(manifest: dict, edits: list[tuple[int, object, bool]]) -> object:
    out: object = json.loads(json.dumps(manifest))
    for index, value, delete in edits:
        places = _paths(out)
        place = places[index % len(places)]
        if not place:
            out = value
            continue
        parent = out
        for key in place[:-1]:
            parent = parent[key]
        if delete and isinstance(parent, dict):
            parent.pop(place[-1])
        else:
            parent[place[-1]] = value
    return out


@pytest.fixture(scope="module")
def fuzz_copy(tiny_dataset, tmp_path_factory) -> Path:
    return Path(shutil.copytree(tiny_dataset, tmp_path_factory.mktemp("fuzz") / "copy"))


@settings(max_examples=int(os.environ.get("BODYX_FUZZ_EXAMPLES", "25")), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(edits=st.lists(st.tuples(st.integers(0, 10**6), JSON_VALUES, st.booleans()), min_size=1, max_size=3),
       as_progress=st.booleans())
def test_fuzz_a_mutated_manifest_is_refused_in_one_line_by_both_halves(fuzz_copy, tiny_dataset, capsys, edits,
                                                                       as_progress):
    """`as_progress`: the mutated record is an unfinished run's `.progress.json` (no manifest)."""
    manifest = json.loads((tiny_dataset / "manifest.json").read_text())
    (fuzz_copy / "manifest.json").unlink(missing_ok=True)
    (fuzz_copy / PROGRESS).unlink(missing_ok=True)
    mutated = _mutate(_progress(manifest) if as_progress else manifest, edits)
    record_file = fuzz_copy / (PROGRESS if as_progress else "manifest.json")
    record_file.write_text(json.dumps(mutated, allow_nan=True))
    # the evaluator: verify lists problems (1) or passes (0); nothing escapes
    code = eval_main(["verify", str(fuzz_copy), "--no-progress"])
    out = capsys.readouterr()
    assert code in (0, 1, 2) and "Traceback" not in out.err, out.err
    if code == 2:
        assert out.err.strip().count("\n") == 0, out.err
    # the generator's resume reading: a record or one InputError line, nothing else
    cfg = build_config("tiny", None, {"seed": 0})
    try:
        record = check_output(fuzz_copy, resume=True)
        kept = _kept_shards(fuzz_copy, record, cfg)
    except InputError as exc:
        assert isinstance(exc, ConfigError) and "\n" not in str(exc)
        assert str(record_file) in str(exc) or "different config" in str(exc)
    else:
        assert set(kept) <= set(range(cfg.episodes))
        assert all(s["path"] == f"frames/episode-{e:06d}.parquet" for e, i in kept.items() for s in i["shards"])
    assert _same_but_the_record(fuzz_copy, tiny_dataset)


def _same_but_the_record(copy: Path, original: Path) -> bool:
    """Reading a record removed and changed nothing: every shard and asset as rendered."""
    def files(root: Path) -> dict[str, str]:
        return {str(p.relative_to(root)): sha256_file(p) for p in root.rglob("*")
                if p.is_file() and p.name not in ("manifest.json", PROGRESS)}
    return files(copy) == files(original)
