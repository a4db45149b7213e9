"""`bodyx-eval`'s boundary: every argument is typed when it is parsed, bad input is one
line and exit 2 with nothing written, and a write the machine refuses (a file-size
limit, a full disk) is one line and exit 1 with no file left; never a traceback.

Runs the real CLI, in-process (`main(argv)`) or as a subprocess where the fault must be
real: argv bytes that are not UTF-8, RLIMIT_FSIZE, a 1 MB tmpfs.
"""
from __future__ import annotations

import os
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import rerun.chunk as rc

from bodyx_eval.cli import main

pytestmark = pytest.mark.integration   # the evaluator's process boundary: exit codes and one-line errors of subprocesses

CLI = Path(sys.executable).with_name("bodyx-eval")
BAD_NAME = os.fsdecode(b"bad\xff")   # a name whose bytes are not UTF-8 (held as a surrogate escape)


def _one_error_line(argv: list[str], capsys, code: int = 2) -> str:
    """`main(argv)` returns `code` with exactly one line on stderr, naming its sub-command."""
    assert main(argv) == code
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip() and not line.startswith("recording")]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"bodyx-eval {argv[0]}: error: "), lines
    return lines[0]


def _files_under(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*"))


# ------------------------------------------------------------------ parse-time types
@pytest.mark.parametrize("command", ["ablate", "dense"])
@pytest.mark.parametrize("seed", ["-1", "4294967296"])
def test_a_seed_outside_0_to_2_32_is_one_line(tiny_dataset, tmp_path, capsys, command, seed):
    out = tmp_path / "r"
    line = _one_error_line([command, str(tiny_dataset), "--out", str(out), "--seed", seed], capsys)
    assert f"argument --seed: expected a seed in 0..4294967295, got {seed}" in line
    assert not out.exists()


@pytest.mark.parametrize("argv", [
    ["verify", "{bad}"],
    ["ablate", "{bad}", "--out", "{out}"],
    ["ablate", "{data}", "--out", "{bad}"],
    ["dense", "{bad}", "--out", "{out}"],
    ["dense", "{data}", "--out", "{bad}"],
    ["view", "{bad}", "--out", "{out}.rrd"],
    ["view", "{data}", "--out", "{bad}.rrd"],
    ["view", "{data}", "--save", "{bad}.rrd"],
    ["view", "{data}", "--out", "{out}.rrd", "--results", "{bad}"],
])  # fmt: skip
def test_a_path_that_is_not_utf8_is_one_line(tiny_dataset, tmp_path, capsys, argv):
    """Printing such a path once raised UnicodeEncodeError; now it is refused as it is
    parsed, and the line shows its bytes escaped."""
    work = tmp_path / "work"
    work.mkdir()
    values = {"bad": str(work / BAD_NAME), "out": str(work / "out"), "data": str(tiny_dataset)}
    line = _one_error_line([part.format(**values) for part in argv], capsys)
    assert "is not valid UTF-8" in line and "bad\\udcff" in line
    assert _files_under(work) == []


def test_a_path_that_is_not_utf8_is_one_line_from_real_argv_bytes(tiny_dataset, tmp_path):
    """The same through the installed script, with the name as raw bytes in argv."""
    out = os.fsencode(tmp_path) + b"/bad\xff.rrd"
    done = subprocess.run([str(CLI), "view", str(tiny_dataset), "--out", out], capture_output=True, timeout=120)
    err = done.stderr.decode("utf-8")   # the line itself is UTF-8: the odd byte is shown escaped
    assert done.returncode == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("bodyx-eval view: error: argument --out: ") and "not valid UTF-8" in err
    assert list(tmp_path.iterdir()) == []


def test_ablate_out_empty_is_refused_not_the_current_directory(tiny_dataset, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    line = _one_error_line(["ablate", str(tiny_dataset), "--out", "", "--classifiers", "chance",
                            "--attributes", "luminance", "--max-frames", "5"], capsys)
    assert "argument --out: expected a path, got an empty string" in line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv, message", [
    (["ablate", "--episodes", "0"], "argument --episodes: expected a number of episodes in 1..1000000"),
    (["ablate", "--max-frames", "-5"], "argument --max-frames: expected a number of frames in 1..1000000000, got -5"),
    (["ablate", "--workers", "0"], "argument --workers: expected a number of worker processes in 1..1024, got 0"),
    (["ablate", "--centre", "100"], "argument --centre: expected a side in pixels in 2..64, got 100"),
    (["ablate", "--min-valid", "0"], "argument --min-valid: expected a number of visits in 1.."),
    (["ablate", "--centre", "x"], "argument --centre: expected a side in pixels in 2..64, got 'x'"),
    (["dense", "--patch", "0"], "argument --patch: expected a size in pixels in 1..4096, got 0"),
    (["dense", "--stride", "99999"], "argument --stride: expected a size in pixels in 1..4096, got 99999"),
    (["dense", "--max-fit", "0"], "argument --max-fit: expected a number of rows in 1..1000000000, got 0"),
    (["dense", "--workers", "2000"], "argument --workers: expected a number of worker processes in 1..1024"),
    (["dense", "--max-frames", "1e3"], "argument --max-frames: expected a number of frames in 1..1000000000, "
                                       "got '1e3'"),
])  # fmt: skip
def test_counts_out_of_range_are_one_line_at_parse_time(tiny_dataset, tmp_path, capsys, argv, message):
    out = tmp_path / "r"
    line = _one_error_line([argv[0], str(tiny_dataset), "--out", str(out), *argv[1:]], capsys)
    assert message in line
    assert not out.exists()


def test_an_unknown_sub_command_and_a_missing_one_are_one_line(capsys):
    assert main(["nope"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("bodyx-eval: error: argument command: invalid choice: 'nope'")
    assert main([]) == 2
    assert capsys.readouterr().err == "bodyx-eval: error: the following arguments are required: command\n"


# ------------------------------------------------------------------ view's destination
@pytest.mark.parametrize("destination", [["--out", "{tmp}/x.rrd"], ["--stdout"]])
def test_view_of_a_directory_without_a_manifest_is_one_line(tmp_path, capsys, destination):
    empty = tmp_path / "empty"
    empty.mkdir()
    line = _one_error_line(["view", str(empty), *[d.format(tmp=tmp_path) for d in destination]], capsys)
    assert f"{empty}/manifest.json: missing" in line and "not a (finished) dataset" in line
    assert _files_under(tmp_path) == [empty]
    assert capsys.readouterr().out == ""   # --stdout: not one byte of a recording either


def test_view_out_under_a_missing_directory_creates_it_as_ablate_does(tiny_dataset, tmp_path, capsys):
    out = tmp_path / "no" / "such" / "x.rrd"
    assert main(["view", str(tiny_dataset), "--out", str(out), "--max-frames", "2", "--voxel", "0.001"]) == 0
    assert f"wrote {out}: 2 frames" in capsys.readouterr().err
    frames = [chunk for chunk in rc.RrdReader(out).store().stream() if chunk.entity_path == "/world/left_camera/rgb"]
    # 1 mm voxels, the lower bound: open3d accepts them
    assert sum(chunk.to_record_batch().num_rows for chunk in frames) == 2
    assert sorted(p.name for p in out.parent.iterdir()) == ["x.rrd"]


def test_view_out_under_a_file_is_one_line_before_the_dataset_is_read(tmp_path, capsys):
    (tmp_path / "a-file").write_text("x")
    line = _one_error_line(["view", str(tmp_path / "missing-dataset"), "--out", str(tmp_path / "a-file" / "x.rrd")],
                           capsys)
    assert "cannot write there" in line and "a-file is not a directory" in line   # the destination is checked first


# ------------------------------------------------------------------ the machine refuses a write
def _limit_file_size(limit: int):
    return lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))


@pytest.mark.parametrize("limit", [1024, 64_000])
def test_view_past_a_file_size_limit_is_one_line_exit_1_and_no_file(tiny_dataset, tmp_path, limit):
    """RLIMIT_FSIZE makes a write past the limit EFBIG (Python ignores SIGXFSZ). rerun's own
    file sink logged that and then blocked for good (`ulimit -f 1`: over 15 min); the
    timeout turns such a hang into a failure here."""
    out = tmp_path / "rec" / "x.rrd"
    done = subprocess.run([str(CLI), "view", str(tiny_dataset), "--out", str(out)], capture_output=True, text=True,
                          preexec_fn=_limit_file_size(limit), timeout=180)  # fmt: skip
    lines = [line for line in done.stderr.splitlines() if line.strip() and not line.startswith("recording")]
    assert done.returncode == 1, done.stderr
    assert lines == [f"bodyx-eval view: error: [Errno 27] {out}: cannot write the recording (File too large); "
                     "no file was left"], done.stderr
    assert list(out.parent.iterdir()) == []


def _can_mount_tmpfs() -> bool:
    unshare = shutil.which("unshare")
    if os.geteuid() != 0 or unshare is None:
        return False
    probe = subprocess.run([unshare, "--mount", "--propagation", "private", "sh", "-c",
                            "mount -t tmpfs -o size=64k tmpfs /mnt"], capture_output=True)  # fmt: skip
    return probe.returncode == 0


@pytest.mark.skipif(not _can_mount_tmpfs(), reason="a tmpfs needs root and mount namespaces")
def test_view_on_a_full_disk_is_one_line_exit_1_and_no_file(tiny_dataset, tmp_path):
    """A real full disk: a 1 MB tmpfs in a private mount namespace (gone with the process);
    the recording is about 7 MB. What is left on the tmpfs is listed before it goes."""
    disk = tmp_path / "disk"
    disk.mkdir()
    script = 'mount -t tmpfs -o size=1m tmpfs "$1" && "$2" view "$3" --out "$1/x.rrd"; rc=$?; ls -A "$1"; exit $rc'
    done = subprocess.run(["unshare", "--mount", "--propagation", "private", "sh", "-c", script, "sh",
                           str(disk), str(CLI), str(tiny_dataset)], capture_output=True, text=True, timeout=180)
    lines = [line for line in done.stderr.splitlines() if line.strip() and not line.startswith("recording")]
    assert done.returncode == 1, done.stderr
    assert lines == [f"bodyx-eval view: error: [Errno 28] {disk}/x.rrd: cannot write the recording "
                     "(No space left on device); no file was left"], done.stderr
    assert done.stdout == ""   # `ls -A` of the full tmpfs: empty
