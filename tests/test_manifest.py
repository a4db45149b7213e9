"""The manifest's typed schema and its paths (bodyx.schema.manifest): a wrong type is one
line naming the field, in verify and in every reader alike; a path that leaves the
dataset is refused before anything is opened."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from bodyx.files import sha256_file
from bodyx_eval.dataset import Dataset
from bodyx_eval.errors import BodyxError
from bodyx_eval.verify import verify_dataset
from conftest import edit_manifest


def set_in(obj, dotted: str, value) -> None:
    keys = [int(k) if k.isdigit() else k for k in dotted.replace("[", ".").replace("]", "").split(".")]
    for key in keys[:-1]:
        obj = obj[key]
    obj[keys[-1]] = value


BAD_TYPES = [
    ("cameras.height", None, "cameras.height: expected a valid integer, got null"),
    ("cameras.baseline", "x", 'cameras.baseline: expected a valid number, got "x"'),
    ("cameras", [], "cameras: expected an object, got []"),
    ("shards[1].episode", "x", 'shards[1].episode: expected a valid integer, got "x"'),
    ("shards[1].path", 5, "shards[1].path: expected a valid string, got 5"),
    ("robot.parts", {}, "robot.parts: "),
    ("robot.joints[0].lower", True, "robot.joints[0].lower: expected a valid number, got true"),
    ("cameras.K", [[1, 0], [0, 1]], "cameras.K[0]: "),
    ("shards[0].rows", -3, "shards[0].rows: "),
]


@pytest.mark.parametrize("field, value, line", BAD_TYPES, ids=[b[0] for b in BAD_TYPES])
def test_a_wrong_type_is_one_line_naming_the_field_in_verify_and_the_reader(copy, field, value, line):
    edit_manifest(copy, lambda m: set_in(m, field, value))
    problems = verify_dataset(copy)
    assert any(line in p for p in problems), problems
    with pytest.raises(BodyxError, match=line.split(":")[0].replace("[", r"\[").replace("]", r"\]")) as exc:
        Dataset.open(copy)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("command", ["verify", "ablate"])
def test_the_clis_refuse_a_wrong_type_in_one_line_with_exit_2(copy, tmp_path, command):
    edit_manifest(copy, lambda m: set_in(m, "cameras.height", None))
    args = [str(copy)] + (["--out", str(tmp_path / "r")] if command == "ablate" else [])
    proc = subprocess.run([sys.executable, "-m", "bodyx_eval.cli", command, *args], capture_output=True, text=True)
    assert "Traceback" not in proc.stderr
    text = (proc.stdout + proc.stderr).strip()
    assert "cameras.height: expected a valid integer, got null" in text
    # verify lists problems (its documented code 1); ablate refuses its input (2)
    assert proc.returncode == (1 if command == "verify" else 2)
    if command == "ablate":
        assert proc.stderr.strip().count("\n") == 0


def _outside_copy(copy: Path, tmp_path: Path) -> tuple[Path, str]:
    """Shard 0 copied outside the dataset: byte-identical, so its real sha256 matches."""
    shard = copy / "frames" / "episode-000000.parquet"
    outside = tmp_path / "elsewhere" / "episode-000000.parquet"
    outside.parent.mkdir()
    shutil.copy(shard, outside)
    assert sha256_file(outside) == sha256_file(shard)
    return outside, sha256_file(outside)


@pytest.mark.parametrize("how", ["absolute", "dotdot", "symlink"])
def test_a_valid_shard_outside_the_dataset_is_refused(copy, tmp_path, how):
    outside, digest = _outside_copy(copy, tmp_path)
    if how == "symlink":
        link = copy / "frames" / "episode-000000.parquet"
        link.unlink()
        os.symlink(outside, link)
        expect = "outside the dataset directory"
    else:
        path = str(outside) if how == "absolute" else os.path.relpath(outside, copy)
        edit_manifest(copy, lambda m: m["shards"][0].update(path=path, sha256=digest))
        expect = "absolute" if how == "absolute" else "contains '..'"
    with pytest.raises(BodyxError, match=expect):
        Dataset.open(copy)
    problems = verify_dataset(copy)
    assert any("shards[0].path" in p and expect in p for p in problems), problems
    assert not any(str(outside) in p and "shards[0].path" not in p for p in problems)   # never opened


def test_robot_files_outside_the_dataset_are_refused(copy, tmp_path):
    edit_manifest(copy, lambda m: m["robot"].update(urdf="../robot.urdf"))
    assert any("robot.urdf: " in p and "'..'" in p for p in verify_dataset(copy))
    edit_manifest(copy, lambda m: m["robot"].update(urdf="robot.urdf"))
    urdf = copy / "robot.urdf"
    text = urdf.read_text()
    if 'filename="' not in text:
        pytest.skip("the tiny robot has no mesh to point outside")
    start = text.index('filename="') + len('filename="')
    urdf.write_text(text[:start] + "/etc/hostname" + text[text.index('"', start):])
    edit_manifest(copy, lambda m: m["robot"].update(urdf_sha256=sha256_file(urdf)))
    assert any("mesh filename '/etc/hostname' is absolute" in p for p in verify_dataset(copy))
