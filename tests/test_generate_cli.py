"""Generator CLI: determinism, resume after a kill, bad input, summary."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bodyx.contract import dataset_schema_version
from conftest import ROOT, edit_manifest, generate_dataset, run_generate
from generate.config import ConfigError, load_toml


def shard_hashes(root: Path) -> dict[str, str]:
    return {s["path"]: s["sha256"] for s in json.loads((root / "manifest.json").read_text())["shards"]}


def test_summary_and_manifest(tiny_dataset):
    m = json.loads((tiny_dataset / "manifest.json").read_text())
    assert m["schema_version"] == "1.1"
    assert m["totals"]["frames"] == 3 * 40 and m["totals"]["episodes"] == 3
    assert [j["name"] for j in m["robot"]["joints"]][:2] == ["head_pan", "head_tilt"]
    assert m["config"]["preset"] == "tiny" and m["seed"] == 0
    assert m["pybullet"]["renderer"] in ("egl", "tiny")
    assert {s["episode"] for s in m["shards"]} == {0, 1, 2}
    assert (tiny_dataset / "robot.urdf").is_file() and (tiny_dataset / "textures" / "robot_fine.png").is_file()
    assert not (tiny_dataset / ".progress.json").exists()
    assert not list(tiny_dataset.rglob("*.tmp"))


@pytest.mark.integration   # a pool of two workers
def test_same_seed_same_bytes_with_other_worker_count(tiny_dataset, tmp_path):
    out = tmp_path / "again"
    run_generate("--preset", "tiny", "--seed", "0", "--out", str(out), "--workers", "2")
    assert shard_hashes(out) == shard_hashes(tiny_dataset)
    for asset in ("robot.urdf", "textures/robot_fine.png", "textures/robot_coarse.png", "meshes/forearm.obj"):
        assert (out / asset).read_bytes() == (tiny_dataset / asset).read_bytes(), asset
    other = tmp_path / "seed1"
    generate_dataset("--preset", "tiny", "--seed", "1", "--out", str(other), "--episodes", "1")
    assert shard_hashes(other)["frames/episode-000000.parquet"] != shard_hashes(tiny_dataset)["frames/episode-000000.parquet"]


def test_one_episode_regenerated_alone(tiny_dataset, tmp_path):
    """Delete one episode of a copy and --resume: only it is redone, bit-identical."""
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(tiny_dataset, copy)
    (copy / "frames" / "episode-000001.parquet").unlink()
    keep = (copy / "frames" / "episode-000000.parquet").stat().st_mtime_ns
    generate_dataset("--preset", "tiny", "--seed", "0", "--out", str(copy), "--resume")
    assert shard_hashes(copy) == shard_hashes(tiny_dataset)
    assert (copy / "frames" / "episode-000000.parquet").stat().st_mtime_ns == keep


@pytest.mark.integration   # a killed subprocess
def test_resume_after_kill_mid_episode(tiny_dataset, tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "generate.cli", "--quiet", "--preset", "tiny", "--seed", "0", "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    progress = out / ".progress.json"
    deadline = time.time() + 120
    try:
        while time.time() < deadline:  # wait until one episode is done and the next is under way
            if progress.exists():
                try:
                    done = json.loads(progress.read_text())["episodes"]
                except (json.JSONDecodeError, KeyError):
                    done = {}
                if len(done) >= 1 and list(out.glob("frames/*.tmp")):
                    break
            time.sleep(0.02)
        else:
            pytest.fail("generator did not reach the second episode in time")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert not (out / "manifest.json").exists(), "a killed run must not look finished"
    run_generate("--preset", "tiny", "--seed", "0", "--out", str(out), "--resume")
    assert shard_hashes(out) == shard_hashes(tiny_dataset)
    assert not list(out.rglob("*.tmp"))


def _fails(args, tmp_path) -> str:
    proc = run_generate(*args, check=False)
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    return lines[0]


@pytest.mark.parametrize("args, expect", [
    (["--preset", "nope"], "valid presets: paper"),
    (["--set", "world.nope=3"], "unknown config key 'world.nope'"),
    (["--set", "camera.width"], "expected KEY=VALUE"),
    (["--renderer", "vulkan"], "one of auto, egl, tiny"),
    (["--width", "-5"], "--width: expected a width (px) in 16..4096"),
    (["--height", "100000"], "--height: expected a height (px) in 16..4096"),
    (["--episodes", "0"], "episodes"),
    (["--format", "csv"], "formats"),
    (["--workers", "0"], "--workers"),
    (["--set", "world.n_objects=many"], "expected an integer"),
    (["--format", "parquet,parquet"], "each format at most once"),
    (["--format", ""], "formats"),
    (["--set", "noise.sensor_sigma=inf"], "expected a finite number, got inf"),
    (["--set", "camera.baseline=nan"], "expected a finite number, got nan"),
    (["--seed", "-1"], "--seed: expected a seed in 0..4294967295"),
    (["--seed", "4294967296"], "--seed: expected a seed in 0..4294967295"),
    (["--set", "seed=4294967296"], "config key 'seed': expected a seed in 0..4294967295"),
    (["--set", "frame_period_ns=5e18"], "config key 'frame_period_ns'"),
    (["--set", "preset=bogus"], "use --preset NAME"),
    (["--set", "preset=static"], "use --preset NAME"),
    (["--set", "camera={width = 5}"], "'camera' is a section"),
    (["--frames-per-episode", "0"], "--frames-per-episode: expected"),
    (["--workers", "x"], "--workers: expected a worker count in 1..256"),
])
def test_bad_input_is_one_line_exit_2(args, expect, tmp_path):
    out = tmp_path / "never"
    line = _fails(["--out", str(out), *args], tmp_path)
    assert expect in line
    assert not out.exists()


@pytest.mark.parametrize("kind, expect", [("directory", "is a directory"), ("latin-1", "not UTF-8"),
                                          ("missing", "does not exist")])
def test_a_config_file_that_is_not_toml_text_is_one_line(kind, expect, tmp_path):
    config = tmp_path / "config.toml"
    if kind == "directory":
        config.mkdir()
    elif kind == "latin-1":
        config.write_bytes("[world]\n# größe\n".encode("latin-1"))
    out = tmp_path / "never"
    line = _fails(["--config", str(config), "--out", str(out)], tmp_path)
    assert expect in line and str(config) in line
    assert not out.exists()


@pytest.mark.parametrize("out", ["", "bad-\udcff"])
def test_an_empty_or_non_utf8_out_is_one_line(out, tmp_path):
    """A real argv: the non-UTF-8 byte arrives as a surrogate escape and is printed escaped."""
    proc = subprocess.run([sys.executable, "-m", "generate.cli", "--out", os.fsencode(out)], cwd=tmp_path,
                          capture_output=True)
    lines = proc.stderr.decode("utf-8").strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "argument --out" in lines[0], proc.stderr
    assert os.listdir(tmp_path) == []


def test_set_is_applied_after_the_flags(tmp_path):
    """`--set episodes=2 --episodes 1` makes 2 episodes: --set is applied last (README)."""
    out = tmp_path / "o"
    generate_dataset("--preset", "tiny", "--out", str(out), "--set", "episodes=2", "--episodes", "1",
                 "--frames-per-episode", "2", "--width", "32", "--height", "24", "--set", "world.n_objects=1")
    m = json.loads((out / "manifest.json").read_text())
    assert m["config"]["episodes"] == 2 and m["totals"]["episodes"] == 2


def test_foreign_directory_is_left_alone(tmp_path):
    out = tmp_path / "holiday-photos"
    out.mkdir()
    (out / "beach.jpg").write_bytes(b"precious")
    line = _fails(["--preset", "tiny", "--out", str(out)], tmp_path)
    assert "not a bodyx dataset" in line
    assert sorted(os.listdir(out)) == ["beach.jpg"] and (out / "beach.jpg").read_bytes() == b"precious"


def test_existing_dataset_needs_resume(tiny_dataset, tmp_path):
    before = shard_hashes(tiny_dataset)
    line = _fails(["--preset", "tiny", "--out", str(tiny_dataset)], tmp_path)
    assert "--resume" in line
    listing = sorted(os.listdir(tiny_dataset))
    line = _fails(["--preset", "tiny", "--seed", "5", "--out", str(tiny_dataset), "--resume"], tmp_path)
    assert "different config" in line
    assert shard_hashes(tiny_dataset) == before
    assert sorted(os.listdir(tiny_dataset)) == listing   # refused before the lock: not even a .lock is left


def test_a_dataset_of_another_schema_version_is_not_resumed(copy, tmp_path):
    """Kept shards keep their layout: a 1.0 dataset resumed by a 1.1 generator would list
    1.0 shards under a 1.1 manifest."""
    edit_manifest(copy, lambda m: m.update(schema_version="1.0"))
    before, listing = shard_hashes(copy), sorted(os.listdir(copy))
    line = _fails(["--preset", "tiny", "--out", str(copy), "--resume"], tmp_path)
    assert "schema 1.0" in line and f"writes {dataset_schema_version('png')}" in line
    assert shard_hashes(copy) == before and sorted(os.listdir(copy)) == listing


def test_unwritable_output(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    line = _fails(["--preset", "tiny", "--out", str(blocker / "sub")], tmp_path)
    assert "--out" in line
    line = _fails(["--preset", "tiny", "--config", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")], tmp_path)
    assert "missing.toml" in line


def test_config_file_and_overrides(tmp_path):
    cfg = tmp_path / "small.toml"
    cfg.write_text("episodes = 1\nframes_per_episode = 5\n[camera]\nwidth = 48\nheight = 36\n[world]\nn_objects = 3\n")
    out = tmp_path / "o"
    proc = run_generate("--preset", "tiny", "--config", str(cfg), "--set", "world.n_objects=4", "--out", str(out))
    m = json.loads((out / "manifest.json").read_text())
    assert m["config"]["camera"]["width"] == 48 and m["config"]["world"]["n_objects"] == 4
    assert m["totals"]["frames"] == 5
    assert "body at centre" in proc.stdout and "frames      5" in proc.stdout


def test_paper_preset_body_at_centre_share(tmp_path):
    """With the paper robot and head ranges, 15-40 % of head postures see the body at the centre.

    Small images (the share depends on geometry, not resolution) to keep it fast."""
    out = tmp_path / "paper-small"
    generate_dataset("--preset", "paper", "--out", str(out), "--episodes", "1", "--frames-per-episode", "200",
                 "--width", "64", "--height", "48", "--set", "world.n_objects=5")
    share = json.loads((out / "manifest.json").read_text())["totals"]["body_at_centre_share"]
    assert 0.15 <= share <= 0.40, share


def test_moving_arm_and_static_world(tmp_path):
    """`moving-arm`: arm joints vary per frame; `static`: every episode sees the same world."""
    import pyarrow.parquet as pq

    out = tmp_path / "arm"
    generate_dataset("--preset", "moving-arm", "--out", str(out), "--episodes", "1", "--frames-per-episode", "6",
                 "--width", "32", "--height", "24", "--set", "world.n_objects=2")
    joints = pq.read_table(out / "frames" / "episode-000000.parquet", columns=["joints"])["joints"].to_pylist()
    assert len({tuple(j[2:]) for j in joints}) == 6  # arm joints change every frame

    out = tmp_path / "static"
    generate_dataset("--preset", "static", "--out", str(out), "--episodes", "2", "--frames-per-episode", "3",
                 "--width", "32", "--height", "24", "--set", "world.n_objects=4")
    poses = [pq.read_table(out / "frames" / f"episode-{e:06d}.parquet", columns=["base_pose"])["base_pose"]
             .to_pylist()[0] for e in (0, 1)]
    assert poses[0] == poses[1]


def test_a_config_path_no_file_can_have_is_one_line():
    """A NUL byte in `--config` (found by the fuzz test; argv cannot carry one, an API call can)."""
    with pytest.raises(ConfigError, match="not a usable path"):
        load_toml(Path("a\x00b.toml"))
