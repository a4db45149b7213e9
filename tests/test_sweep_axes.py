"""Every generator axis the sweeps vary really changes the rendered data.

One test per axis: tiny datasets rendered for real with the CLI, a base and a changed one
with the same seed, and the specific difference the axis should make (and, where the
seed makes it possible, that nothing else changed)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from bodyx_eval.dataset import Dataset
from conftest import generate_dataset
from generate.config import PRESETS, WorldConfig, build_config
from generate.robot import PART_COARSE, PART_FINE
from generate.world import sample_world
from generate import seeds

SEED = "3"
TINY = ("--preset", "tiny", "--seed", SEED)
COLS = ["left_rgb", "left_mask", "left_depth", "joints", "base_pose"]


def generate(out: Path, *args: str) -> Path:
    generate_dataset(*args, "--out", str(out))
    return out


def manifest(root: Path) -> dict:
    return json.loads((root / "manifest.json").read_text())


def frames(root: Path, columns=COLS) -> list[dict]:
    return list(Dataset.open(root).iter_frames(columns))


def head_joints(root: Path) -> np.ndarray:
    ds = Dataset.open(root)
    idx = [ds.joint_names.index(n) for n in ("head_pan", "head_tilt")]
    return ds.joints()[:, idx]


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    """tiny, seed 3, one episode of 6 frames: the reference for the texture and episode axes."""
    return generate(tmp_path_factory.mktemp("axes") / "base", *TINY, "--episodes", "1",
                    "--set", "frames_per_episode=6")


# ------------------------------------------------------------------ robot.gaze_jitter_px
def test_gaze_jitter_moves_the_head_within_its_box(tmp_path):
    common = (*TINY, "--episodes", "1", "--set", "frames_per_episode=8", "--set", "robot.postures=lattice")
    still = generate(tmp_path / "j0", *common, "--set", "robot.gaze_jitter_px=0")
    jitter = generate(tmp_path / "j8", *common, "--set", "robot.gaze_jitter_px=8")
    cfg = manifest(still)["config"]
    assert cfg["robot"]["postures"] == "lattice" and manifest(jitter)["config"]["robot"]["gaze_jitter_px"] == 8.0
    f = manifest(still)["cameras"]["K"][1][1]
    j0, j8 = head_joints(still), head_joints(jitter)
    assert j0.shape == j8.shape == (8, 2)
    for axis, (lo, hi) in enumerate((cfg["robot"]["pan_range"], cfg["robot"]["tilt_range"])):
        n = cfg["robot"]["lattice"][axis]
        width = (hi - lo) / n
        c = lo + (np.arange(n) + 0.5) * width
        # jitter 0: only lattice-centre values (float32 in the shard)
        assert np.abs(j0[:, axis, None] - c[None, :]).min(axis=1).max() < 1e-6, (axis, j0[:, axis])
        # the same seed draws the same cells; jitter 8 only offsets within its (capped) box
        half = min(8 / f, width) / 2
        offset = j8[:, axis] - j0[:, axis]
        assert np.abs(offset).max() <= half + 1e-6, (axis, offset, half)
    assert len({tuple(j) for j in j0}) >= 3  # several cells visited
    assert np.all(np.abs(j8 - j0).max(axis=1) > 1e-4), j8 - j0  # every frame's gaze moved
    a, b = frames(still, ["left_rgb"]), frames(jitter, ["left_rgb"])
    assert sum(not np.array_equal(x["left_rgb"], y["left_rgb"]) for x, y in zip(a, b)) == 8


# ---------------------------------------------- texture.coarse_block_px / fine_element_px
def edge_density(rows: list[dict], part: int) -> float:
    """Share of neighbouring pixel pairs on `part` whose colours differ clearly: texture frequency."""
    pairs = edges = 0
    for r in rows:
        m, img = r["left_mask"] == part, r["left_rgb"].astype(int)
        for sl_a, sl_b in (((slice(None), slice(1, None)), (slice(None), slice(None, -1))),
                           ((slice(1, None), slice(None)), (slice(None, -1), slice(None)))):
            both = m[sl_a] & m[sl_b]
            pairs += both.sum()
            edges += (both & (np.abs(img[sl_a] - img[sl_b]).sum(-1) > 40)).sum()
    assert pairs > 500, f"too few pixels of part {part} to judge its texture"
    return edges / pairs


def check_texture_axis(base: Path, changed: Path, part: int, kind: str, meshes_changed: set[str]):
    """Only the textured part's pixels change; the texture's scale in metres and its meshes' UVs follow."""
    mb, mc = manifest(base)["robot"]["textures"][kind], manifest(changed)["robot"]["textures"][kind]
    size_key, metre_key = ("block_px", "block_m") if kind == "coarse" else ("element_px", "element_m")
    assert mb[size_key] != mc[size_key]
    assert mc[metre_key] / mb[metre_key] == pytest.approx(mc[size_key] / mb[size_key], rel=1e-9)
    for mesh in ("upper_arm", "forearm", "hand"):
        same = (base / "meshes" / f"{mesh}.obj").read_bytes() == (changed / "meshes" / f"{mesh}.obj").read_bytes()
        assert same == (mesh not in meshes_changed), mesh
    # The texture tiles themselves are the same seeded images: the size is applied through
    # the meshes' UVs, so a scale sweep changes only the scale, not the random pattern.
    for name in ("robot_fine.png", "robot_coarse.png"):
        assert (base / "textures" / name).read_bytes() == (changed / "textures" / name).read_bytes(), name
    a, b = frames(base), frames(changed)
    assert len(a) == len(b) == 6
    diffs = []
    for x, y in zip(a, b):
        assert np.array_equal(x["left_mask"], y["left_mask"]) and np.array_equal(x["joints"], y["joints"])
        on_part = x["left_mask"] == part
        assert np.array_equal(x["left_rgb"][~on_part], y["left_rgb"][~on_part])  # nothing else changed
        diffs.append(np.abs(x["left_rgb"][on_part].astype(int) - y["left_rgb"][on_part].astype(int)))
    d = np.concatenate(diffs)
    assert d.size > 1000 and d.mean() > 20, d.mean()
    return edge_density(a, part), edge_density(b, part)


def test_coarse_block_px_rescales_the_coarse_part(base, tmp_path):
    changed = generate(tmp_path / "coarse8", *TINY, "--episodes", "1", "--set", "frames_per_episode=6",
                       "--set", "texture.coarse_block_px=8")
    assert manifest(base)["config"]["texture"]["coarse_block_px"] == 24.0
    e24, e8 = check_texture_axis(base, changed, PART_COARSE, "coarse", {"upper_arm"})
    assert e8 > 2 * e24, (e24, e8)  # 3x smaller blocks: many more block edges in the image


def test_fine_element_px_rescales_the_fine_part(base, tmp_path):
    changed = generate(tmp_path / "fine4", *TINY, "--episodes", "1", "--set", "frames_per_episode=6",
                       "--set", "texture.fine_element_px=4")
    assert manifest(base)["config"]["texture"]["fine_element_px"] == 1.5
    e15, e4 = check_texture_axis(base, changed, PART_FINE, "fine", {"forearm", "hand"})
    assert e4 < 0.75 * e15, (e15, e4)  # larger dots: fewer dot edges in the image


# --------------------------------------------------------------------- world.light_change
def test_light_change_relights_the_same_worlds(tmp_path):
    """The light is not recorded per episode, so: (1) the sampled light itself, and (2) the
    same worlds rendered both ways. Lattice 1x1 without jitter pins the head posture and
    noise is off, so only the light can differ between the two datasets."""
    # (1) false: one light for every episode; true: a new one per episode
    for change in (False, True):
        cfg = build_config("tiny", overrides={"world.light_change": change})
        lights = [sample_world(cfg, np.random.default_rng(seeds.episode_seed(3, e))).light for e in range(4)]
        distinct = {(l.direction, l.colour, l.ambient, l.diffuse, l.specular) for l in lights}
        assert len(distinct) == (4 if change else 1), distinct

    # (2) rendered
    common = (*TINY, "--episodes", "3", "--set", "frames_per_episode=1", "--set", "robot.postures=lattice",
              "--set", "robot.lattice=1,1", "--set", "noise.exposure_sigma=0", "--set", "noise.sensor_sigma=0")
    on = generate(tmp_path / "light-on", *common)
    off = generate(tmp_path / "light-off", *common, "--set", "world.light_change=false")
    assert manifest(on)["config"]["world"]["light_change"] is True
    assert manifest(off)["config"]["world"]["light_change"] is False
    a, b = frames(on), frames(off)
    assert [x["episode"] for x in a] == [x["episode"] for x in b] == [0, 1, 2]
    for x, y in zip(a, b):
        for col in ("left_mask", "left_depth", "joints", "base_pose"):  # the same world and posture ...
            assert np.array_equal(x[col], y[col]), (x["episode"], col)
        d = np.abs(x["left_rgb"].astype(int) - y["left_rgb"].astype(int))
        assert d.mean() > 2.0, (x["episode"], d.mean())  # ... lit differently in every episode
        assert (d.max(-1) > 0).mean() > 0.5, x["episode"]  # across most of the image


# ------------------------------------------------------------------ preset large-room
def test_large_room_preset_sees_farther(tmp_path):
    common = ("--seed", SEED, "--episodes", "2", "--set", "frames_per_episode=6", "--width", "96", "--height", "72",
              "--set", "world.n_objects=10")
    paper = generate(tmp_path / "paper", "--preset", "paper", *common)
    large = generate(tmp_path / "large", "--preset", "large-room", *common)
    cp, cl = manifest(paper)["config"]["world"], manifest(large)["config"]["world"]
    assert cp["room_size"] == list(WorldConfig().room_size)
    assert cl["room_size"] == list(PRESETS["large-room"]["world.room_size"]) != cp["room_size"]

    def world_depth(root):
        d = [r["left_depth"][(r["left_mask"] == 0) & (r["left_depth"] > 0)]
             for r in frames(root, ["left_depth", "left_mask"])]
        return np.concatenate(d).astype(float) / 1000.0  # m

    dp, dl = world_depth(paper), world_depth(large)
    assert dp.size > 10_000 and dl.size > 10_000
    # nothing in the paper room is farther than its far corner seen from the base's farthest position
    reach = cp["base_travel"]
    assert dp.max() < np.hypot(np.hypot(cp["room_size"][0] / 2 + reach, cp["room_size"][1] / 2 + reach),
                               cp["room_height"])
    assert dl.max() > 1.3 * dp.max(), (dp.max(), dl.max())
    assert np.percentile(dl, 90) > 1.3 * np.percentile(dp, 90), (np.percentile(dp, 90), np.percentile(dl, 90))
    assert np.median(dl) > np.median(dp), (np.median(dp), np.median(dl))


# ------------------------------------------------------------------------------ episodes
def test_more_episodes_add_new_worlds(base, tmp_path):
    three = generate(tmp_path / "three", *TINY, "--episodes", "3", "--set", "frames_per_episode=6")
    m1, m3 = manifest(base), manifest(three)
    assert len(m1["shards"]) == 1 and len(m3["shards"]) == 3
    assert sorted(s["episode"] for s in m3["shards"]) == [0, 1, 2]
    assert sorted(p.name for p in (three / "frames").glob("*.parquet")) == [
        f"episode-{e:06d}.parquet" for e in range(3)]
    # episode 0 does not depend on how many episodes follow it
    assert pq.read_table(three / "frames" / "episode-000000.parquet").equals(
        pq.read_table(base / "frames" / "episode-000000.parquet"))
    rows = frames(three, ["base_pose", "left_depth"])
    poses = {}
    for r in rows:
        poses.setdefault(r["episode"], set()).add(tuple(np.asarray(r["base_pose"]).tolist()))
    assert all(len(p) == 1 for p in poses.values()), poses  # one world per episode ...
    pose = [next(iter(poses[e])) for e in range(3)]
    for i in range(3):
        for j in range(i + 1, 3):  # ... and a different one in each
            assert np.hypot(pose[i][0] - pose[j][0], pose[i][1] - pose[j][1]) > 0.01 or \
                abs(pose[i][2] - pose[j][2]) > 0.01, (i, j, pose)
    first = {r["episode"]: r["left_depth"] for r in reversed(rows)}
    assert not np.array_equal(first[0], first[1]) and not np.array_equal(first[1], first[2])
