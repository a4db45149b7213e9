"""`bodyx-generate --resume` against hostile and damaged directories: a record that
breaks the schema is one line naming the field and how to proceed (exit 2, nothing
touched); shard paths come from the contract, never from the old record; a symlink out
of --out is refused before anything is written; and a run whose first write failed
(before any resume record) is resumed from scratch, removing only its own files."""
from __future__ import annotations

import json
import os
import resource
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from bodyx.files import sha256_file
from bodyx_eval.verify import verify_dataset
from conftest import ROOT, edit_manifest
from generate.cli import main as generate_main
from generate.lifecycle import DatasetLock
from generate.manifest import PROGRESS
from generate.run import OutputError

TINY = ["--quiet", "--preset", "tiny", "--seed", "0"]


def snapshot(root: Path) -> dict[str, str]:
    """Every file under `root` (links not followed) and its sha256 (or link target)."""
    out = {}
    for path in sorted(root.rglob("*")):
        if path.is_symlink():
            out[str(path.relative_to(root))] = "-> " + os.readlink(path)
        elif path.is_file():
            out[str(path.relative_to(root))] = sha256_file(path)
    return out


def resume(out: Path, capsys, *extra: str) -> tuple[int, list[str]]:
    code = generate_main([*TINY, "--out", str(out), *extra])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, [ln for ln in err.splitlines() if ln.strip()]


def _set(path: str, value):
    def change(m):
        *parents, last = [int(k) if k.isdigit() else k for k in path.replace("[", ".").replace("]", "").split(".")]
        for key in parents:
            m = m[key]
        m[last] = value
    return change


# (name, how the manifest is damaged, the field the line names); each was an
# AttributeError/TypeError/UnicodeDecodeError traceback from --resume before
DAMAGED = [
    ("a-json-string", "text", '"x"', "(top level): expected a JSON object"),
    ("a-json-number", "text", "5", "(top level): expected a JSON object, got 5"),
    ("shards-a-string", "edit", _set("shards", "x"), 'shards: expected a valid list, got "x"'),
    ("shards-of-numbers", "edit", _set("shards", [1]), "shards[0]: expected an object, got 1"),
    ("a-path-that-is-a-number", "edit", _set("shards[0].path", 5), "shards[0].path: expected a valid string, got 5"),
    ("rows-a-string", "edit", _set("shards[0].rows", "40"), 'shards[0].rows: expected a valid integer, got "40"'),
    ("totals-a-string", "edit", _set("totals", "x"), 'totals: expected an object, got "x"'),
    ("pybullet-a-string", "edit", _set("pybullet", "x"), 'pybullet: expected an object, got "x"'),
    ("per-episode-a-list", "edit", _set("totals.per_episode_body_at_centre", [1, 2]),
     "totals.per_episode_body_at_centre: expected an object, got [1, 2]"),
    ("nested-too-deeply", "text", "[" * 100_000 + "]" * 100_000, "is not a JSON manifest record (nested too deeply)"),
    ("a-5000-digit-integer", "text", '{"seed": ' + "1" * 5000 + "}", "is not valid JSON (Exceeds the limit (4300 digits)"),
    ("not-utf-8", "bytes", '{"schema_version": "größe"}'.encode("latin-1"), "is not UTF-8 text"),
    ("an-absolute-shard-path", "edit", _set("shards[0].path", "/etc/hostname"),
     "shards[0].path: '/etc/hostname' is absolute"),
    ("a-dotdot-shard-path", "edit", _set("shards[1].path", "../copy/frames/episode-000001.parquet"),
     "shards[1].path: '../copy/frames/episode-000001.parquet' contains '..'"),
    ("a-misplaced-shard-path", "edit", _set("shards[1].path", "frames/episode-000002.parquet"),
     "shards[1].path: expected 'frames/episode-000001.parquet'"),
]


@pytest.mark.parametrize("how, damage, says", [d[1:] for d in DAMAGED], ids=[d[0] for d in DAMAGED])
def test_a_damaged_manifest_is_one_line_exit_2_and_says_how_to_proceed(copy, capsys, how, damage, says):
    manifest = copy / "manifest.json"
    if how == "text":
        manifest.write_text(damage)
    elif how == "bytes":
        manifest.write_bytes(damage)
    else:
        edit_manifest(copy, damage)
    before = snapshot(copy)
    code, lines = resume(copy, capsys, "--resume")
    assert code == 2 and len(lines) == 1, lines
    assert str(manifest) in lines[0] and says in lines[0], lines
    assert "remove it and --resume" in lines[0] and "another --out" in lines[0]
    assert snapshot(copy) == before


@pytest.mark.parametrize("kind", ["fifo", "directory"])
def test_a_record_that_is_not_a_regular_file_is_refused_without_reading_it(copy, capsys, kind):
    """A FIFO would block the read forever."""
    manifest = copy / "manifest.json"
    manifest.unlink()
    os.mkfifo(manifest) if kind == "fifo" else manifest.mkdir()
    code, lines = resume(copy, capsys, "--resume")
    assert code == 2 and len(lines) == 1 and f"'{manifest}' is not a regular file" in lines[0], lines


def test_a_damaged_resume_record_is_one_line_too(copy, capsys):
    manifest = json.loads((copy / "manifest.json").read_text())
    record = {k: v for k, v in manifest.items() if k not in ("shards", "totals")}
    record["episodes"] = {"0": {"shards": "x", "frames": 40, "body_at_centre": 3}}
    (copy / PROGRESS).write_text(json.dumps(record))
    (copy / "manifest.json").unlink()
    before = snapshot(copy)
    code, lines = resume(copy, capsys, "--resume")
    assert code == 2 and len(lines) == 1 and "episodes.0.shards: expected a valid list" in lines[0], lines
    assert str(copy / PROGRESS) in lines[0] and snapshot(copy) == before


@pytest.mark.parametrize("subdir", ["frames", "mcap"])
def test_a_shard_directory_linked_outside_is_refused_and_nothing_is_written_there(copy, tmp_path, capsys, subdir):
    elsewhere = tmp_path / "elsewhere"
    if subdir == "frames":
        shutil.move(copy / "frames", elsewhere)
    else:
        elsewhere.mkdir()
    os.symlink(elsewhere, copy / subdir)
    (copy / "frames" / "episode-000001.parquet").unlink()   # an episode to redo: the run would write it there
    before, outside = snapshot(copy), snapshot(elsewhere)
    code, lines = resume(copy, capsys, "--resume")
    assert code == 2 and len(lines) == 1, lines
    assert f"'{subdir}' is a symlink to '{elsewhere}', outside the dataset directory" in lines[0]
    assert snapshot(copy) == before and snapshot(elsewhere) == outside


def test_a_shard_linked_to_a_file_outside_is_refused(copy, tmp_path, capsys):
    shard = copy / "frames" / "episode-000000.parquet"
    outside = tmp_path / "outside.parquet"
    shutil.move(shard, outside)
    os.symlink(outside, shard)
    code, lines = resume(copy, capsys, "--resume")
    assert code == 2 and len(lines) == 1 and "'frames/episode-000000.parquet' is a symlink to" in lines[0], lines


def test_paths_are_the_contracts_and_a_linked_shard_is_rendered_again(tiny_dataset, copy, capsys):
    """A shard that is a symlink (inside the dataset, so the schema lets it pass) is not
    kept: it is rendered again under the contract's name, and every path of the new
    manifest is the contract's."""
    shard = copy / "frames" / "episode-000000.parquet"
    shutil.move(shard, copy / "a-copy.parquet")
    os.symlink("../a-copy.parquet", shard)
    code, _ = resume(copy, capsys, "--resume")
    assert code == 0
    assert not shard.is_symlink() and shard.is_file()
    mine = json.loads((copy / "manifest.json").read_text())["shards"]
    reference = json.loads((tiny_dataset / "manifest.json").read_text())["shards"]
    assert [(s["path"], s["sha256"]) for s in mine] == [(s["path"], s["sha256"]) for s in reference]
    assert verify_dataset(copy) == []


def _limit_file_size() -> None:
    """The child's writes beyond 1 kB fail with EFBIG (SIGXFSZ ignored, as Python does)."""
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (1024, 1024))


@pytest.mark.integration   # a failing disk
def test_a_run_whose_first_write_failed_resumes_from_scratch(tiny_dataset, tmp_path, capsys):
    """`(ulimit -f 1; bodyx-generate ...)`: the first asset write fails before any resume
    record exists. Without --resume the directory is said to need it; with --resume the
    run starts over (removing only its own files) and ends byte-identical."""
    out = tmp_path / "f"
    cmd = [sys.executable, "-m", "generate.cli", *TINY, "--out", str(out)]
    failed = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, preexec_fn=_limit_file_size, timeout=300)
    lines = [ln for ln in failed.stderr.splitlines() if ln.strip()]
    assert failed.returncode == 1 and len(lines) == 1 and "run again with --resume" in lines[0], failed.stderr
    assert not (out / PROGRESS).exists() and not (out / "manifest.json").exists() and os.listdir(out)

    code, lines = resume(out, capsys)
    assert code == 2 and len(lines) == 1 and "pass --resume to start it over" in lines[0], lines

    foreign = out / "meshes" / "notes.txt"   # a file the generator never writes: not its to remove
    foreign.write_text("mine")
    code, lines = resume(out, capsys, "--resume")
    assert code == 2 and "not empty and is not a bodyx dataset" in lines[0] and foreign.read_text() == "mine"
    foreign.unlink()

    with DatasetLock(out, OutputError):   # a live run holds the directory: nothing is removed under it
        before = snapshot(out)
        code, lines = resume(out, capsys, "--resume")
        assert code == 2 and "another live run" in lines[0] and snapshot(out) == before, lines

    code, _ = resume(out, capsys, "--resume")
    assert code == 0
    assert snapshot(out) == {k: v for k, v in snapshot(tiny_dataset).items() if k != "manifest.json"} | {
        "manifest.json": sha256_file(out / "manifest.json")}
    mine = json.loads((out / "manifest.json").read_text())["shards"]
    reference = json.loads((tiny_dataset / "manifest.json").read_text())["shards"]
    assert [s["sha256"] for s in mine] == [s["sha256"] for s in reference]
    assert verify_dataset(out) == []
