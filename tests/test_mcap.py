"""MCAP shards: the writer (Foxglove schemas, CRCs, atomic), the evaluator's MCAP frame
source (identical arrays and cell tables to Parquet), rerun's MCAP importer, bad input.

Unit tests use synthetic frames with real PNG bytes; the end-to-end ones generate a tiny
dataset with `bodyx-generate --format parquet,mcap`.
"""
from __future__ import annotations

import json
import re
import shutil
import struct
import subprocess
import sys
from collections import Counter
from datetime import datetime, timezone
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.reader import make_reader
from mcap.records import DataEnd
from mcap.stream_reader import StreamReader
from scipy.spatial.transform import Rotation

from bodyx import contract
from bodyx.contract import COLUMN_NAMES, IMAGE_COLUMNS
from bodyx.files import sha256_file
from bodyx_eval.dataset import Dataset
from bodyx_eval.errors import BodyxError
from bodyx_eval.readers import decode_image
from bodyx_eval.readers.mcap import McapFrameSource, read_shard_manifest, summary_crc_problems
from bodyx_eval.verify import verify_dataset
from generate.writers.base import EncodedFrame, ShardContext
from generate.writers.mcap import McapShardWriter

FOXGLOVE = {
    "/camera/left/image": "foxglove.CompressedImage",
    "/camera/right/image": "foxglove.CompressedImage",
    "/camera/left/depth": "foxglove.RawImage",
    "/camera/left/mask": "foxglove.RawImage",
    "/camera/right/mask": "foxglove.RawImage",
    "/camera/left/mask_colour": "foxglove.CompressedImage",
    "/camera/right/mask_colour": "foxglove.CompressedImage",
    "/camera/left/calibration": "foxglove.CameraCalibration",
    "/camera/right/calibration": "foxglove.CameraCalibration",
    "/tf": "foxglove.FrameTransforms",
    "/joint_states": "foxglove.JointStates",
}
IMAGE_TOPIC = {
    "left_rgb": "/camera/left/image",
    "right_rgb": "/camera/right/image",
    "left_depth": "/camera/left/depth",
    "left_mask": "/camera/left/mask",
    "right_mask": "/camera/right/mask",
}
COLOUR_TOPIC = {"left_mask": "/camera/left/mask_colour", "right_mask": "/camera/right/mask_colour"}
DATA_COLUMNS = [c for c in COLUMN_NAMES if c not in ("episode", "frame")]
# The documented time base (docs/DATASET.md): t_ns after 2000-01-01T00:00:00Z.
EPOCH_NS = int(datetime(2000, 1, 1, tzinfo=timezone.utc).timestamp()) * 1_000_000_000
# The documented mask colours (docs/DATASET.md, the viewer's): world, parts 1, 2, 3.
PALETTE = {0: (30, 30, 30), 1: (230, 25, 75), 2: (60, 180, 75), 3: (0, 130, 200)}

# ----------------------------------------------------------------- synthetic frames
W, H, F, BASELINE = 40, 30, 36.0, 0.07
K = [[F, 0.0, W / 2 - 0.5], [0.0, F, H / 2 - 0.5], [0.0, 0.0, 1.0]]
JOINT_NAMES = ["head_pan", "head_tilt", "shoulder", "elbow"]
LINK_PARENTS = {
    "base": "world",
    "head_pan": "base",
    "head_tilt": "head_pan",
    "left_camera": "head_tilt",
    "right_camera": "head_tilt",
    "upper_arm": "base",
}
HEADER = {
    "schema_version": contract.dataset_schema_version("png"),   # the layout the writer writes (MCAP is PNG only)
    "cameras": {"width": W, "height": H, "K": K, "baseline": BASELINE, "near": 0.05, "far": 10.0,
                "depth_unit": "mm", "convention": "OpenCV", "left_to_right": [BASELINE, 0.0, 0.0]},
    "robot": {"joints": [{"name": n, "lower": -1.0, "upper": 1.0} for n in JOINT_NAMES],
              "parts": {"1": {"name": "fine", "texture": "fine"}, "2": {"name": "coarse", "texture": "coarse"}}},
}  # fmt: skip
URDF = '<robot name="synthetic"><link name="base"/></robot>'


def _png(image: np.ndarray) -> bytes:
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    ok, data = cv2.imencode(".png", image)
    assert ok
    return data.tobytes()


def _pose(yaw: float = 0.0, pitch: float = 0.0, xyz=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("zy", [yaw, pitch]).as_matrix()
    T[:3, 3] = xyz
    return T


OPTICAL = np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 0, 1]], dtype=np.float64)


def synthetic_frames(episode: int, n: int, seed: int = 0) -> list[EncodedFrame]:
    """Random but well-formed frames: a kinematic chain and real PNGs of every kind."""
    rng = np.random.default_rng(seed)
    frames = []
    for i in range(n):
        joints = rng.uniform(-1, 1, len(JOINT_NAMES)).astype(np.float32)
        base_pose = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-3, 3)], dtype=np.float32)
        base = _pose(yaw=float(base_pose[2]), xyz=(float(base_pose[0]), float(base_pose[1]), 0.0))
        pan = base @ _pose(yaw=float(joints[0]), xyz=(0, 0, 1.0))
        tilt = pan @ _pose(pitch=float(joints[1]), xyz=(0, 0, 0.1))
        left = tilt @ _pose(xyz=(0.05, BASELINE / 2, 0)) @ OPTICAL
        right = left @ _pose(xyz=(BASELINE, 0, 0))
        frames.append(
            EncodedFrame(
                episode=episode,
                frame=i,
                t_ns=i * 100_000_000,
                joints=joints,
                base_pose=base_pose,
                left_rgb=_png(rng.integers(0, 256, (H, W, 3), dtype=np.uint8)),
                right_rgb=_png(rng.integers(0, 256, (H, W, 3), dtype=np.uint8)),
                left_depth=_png(rng.integers(0, 20000, (H, W), dtype=np.uint16)),
                left_mask=_png(rng.integers(0, 3, (H, W), dtype=np.uint16)),
                right_mask=_png(rng.integers(0, 3, (H, W), dtype=np.uint16)),
                T_world_left=left.ravel(),
                link_poses={"base": base, "head_pan": pan, "head_tilt": tilt, "left_camera": left,
                            "right_camera": right, "upper_arm": base @ _pose(xyz=(0.2, 0, 0.6))},
            )  # fmt: skip
        )
    return frames


def write_shard(root: Path, frames: list[EncodedFrame], episode: int = 0, header: dict = HEADER):
    context = ShardContext(episode, header, URDF, JOINT_NAMES, LINK_PARENTS)
    writer = McapShardWriter(root, context)
    for frame in frames:
        writer.write(frame)
    return writer.close()


@pytest.fixture
def shard(tmp_path):
    frames = synthetic_frames(episode=0, n=6)
    info = write_shard(tmp_path, frames)
    return tmp_path / info.path, frames, info


def _messages(path: Path) -> list[tuple[str, str, object]]:
    with open(path, "rb") as f:
        return [(c.topic, s.name, m) for s, c, m in make_reader(f, validate_crcs=True).iter_messages()]


def _decode(png: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(png, dtype=np.uint8), cv2.IMREAD_UNCHANGED)


# ------------------------------------------------------------------------- writer
def test_every_topic_has_one_foxglove_message_per_frame(shard):
    path, frames, info = shard
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        schemas = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
        assert {i.compression for i in summary.chunk_indexes} == {"zstd"}
        messages = list(reader.iter_messages())  # CRC of every chunk checked on the way
    for topic, name in FOXGLOVE.items():
        assert schemas[topic].name == name and schemas[topic].encoding == "protobuf"
    assert schemas["/bodyx/frame"].encoding == "jsonschema"
    counts = Counter(c.topic for _, c, _ in messages)
    assert counts == {topic: len(frames) for topic in schemas}
    assert info.rows == len(frames) and info.format == "mcap" and info.path == "mcap/episode-000000.mcap"
    assert info.sha256 == sha256_file(path) and info.bytes == path.stat().st_size


def test_data_section_crc_is_written(shard):
    path, _, _ = shard
    with open(path, "rb") as f:
        ends = [r for r in StreamReader(f, validate_crcs=True).records if isinstance(r, DataEnd)]
    assert len(ends) == 1 and ends[0].data_section_crc != 0


def test_images_are_the_frames_pngs_and_raw_images_decode_identically(shard):
    path, frames, _ = shard
    by_topic: dict[str, list] = {}
    for topic, _, message in _messages(path):
        by_topic.setdefault(topic, []).append(message)
    for column, topic in IMAGE_TOPIC.items():
        for frame, message in zip(frames, by_topic[topic], strict=True):
            assert message.sequence == frame.frame and message.log_time == EPOCH_NS + frame.t_ns
            png = getattr(frame, column)
            if FOXGLOVE[topic] == "foxglove.CompressedImage":
                image = CompressedImage.FromString(message.data)
                assert image.format == "png" and image.data == png
            else:
                image = RawImage.FromString(message.data)
                decoded = np.frombuffer(image.data, dtype="<u2").reshape(image.height, image.width)
                assert image.encoding in ("16UC1", "mono16")
                np.testing.assert_array_equal(decoded, _decode(png))


def _colour(data: bytes) -> np.ndarray:
    """A colour-coded mask message as RGB."""
    image = CompressedImage.FromString(data)
    assert image.format == "png"
    rgb = _decode(image.data)
    assert rgb.dtype == np.uint8 and rgb.ndim == 3 and rgb.shape[2] == 3
    return cv2.cvtColor(rgb, cv2.COLOR_BGR2RGB)


def _painted(mask: np.ndarray) -> np.ndarray:
    return np.array([PALETTE[int(v)] for v in mask.ravel()], dtype=np.uint8).reshape(*mask.shape, 3)


def test_colour_masks_are_the_palette_at_the_exact_masks_part_ids(shard):
    path, frames, _ = shard
    by_topic: dict[str, list] = {}
    for topic, _, message in _messages(path):
        by_topic.setdefault(topic, []).append(message)
    for column, topic in COLOUR_TOPIC.items():
        assert len(by_topic[topic]) == len(frames)
        for frame, message, exact in zip(frames, by_topic[topic], by_topic[IMAGE_TOPIC[column]], strict=True):
            raw = RawImage.FromString(exact.data)
            mask = np.frombuffer(raw.data, dtype="<u2").reshape(raw.height, raw.width)
            assert set(np.unique(mask)) == {0, 1, 2}   # every synthetic frame holds all three labels
            np.testing.assert_array_equal(_colour(message.data), _painted(mask))
            assert CompressedImage.FromString(message.data).frame_id == raw.frame_id
            assert message.sequence == frame.frame and message.log_time == exact.log_time


def test_every_stamp_is_t_ns_after_the_documented_epoch(shard):
    """log time, publish time and every header stamp: 2000-01-01T00:00:00Z + t_ns; the
    frame record keeps t_ns itself (the Parquet value)."""
    path, frames, _ = shard
    t_ns = {frame.frame: frame.t_ns for frame in frames}
    stamped = Counter()
    for topic, schema, message in _messages(path):
        expected = EPOCH_NS + t_ns[message.sequence]
        assert message.log_time == message.publish_time == expected, topic
        if topic == "/bodyx/frame":
            assert json.loads(message.data)["t_ns"] == t_ns[message.sequence]
            continue
        decoded = {"foxglove.CompressedImage": CompressedImage, "foxglove.RawImage": RawImage,
                   "foxglove.CameraCalibration": CameraCalibration, "foxglove.JointStates": JointStates,
                   "foxglove.FrameTransforms": FrameTransforms}[schema].FromString(message.data)
        stamps = [tf.timestamp for tf in decoded.transforms] if topic == "/tf" else [decoded.timestamp]
        assert [s.ToNanoseconds() for s in stamps] == [expected] * len(stamps), topic
        stamped[topic] += 1
    assert stamped == {topic: len(frames) for topic in FOXGLOVE}
    with open(path, "rb") as f:
        statistics = make_reader(f).get_summary().statistics
    assert datetime.fromtimestamp(statistics.message_start_time // 10**9, timezone.utc) == datetime(2000, 1, 1, tzinfo=timezone.utc)
    assert statistics.message_end_time - statistics.message_start_time == frames[-1].t_ns


def test_the_same_frames_write_the_same_bytes(tmp_path):
    frames = synthetic_frames(episode=0, n=3, seed=4)
    a, b = write_shard(tmp_path / "a", frames), write_shard(tmp_path / "b", frames)
    assert (tmp_path / "a" / a.path).read_bytes() == (tmp_path / "b" / b.path).read_bytes()


def test_calibrations_follow_the_stereo_convention(shard):
    path, _, _ = shard
    calibrations = {t: CameraCalibration.FromString(m.data) for t, _, m in _messages(path) if "calibration" in t}
    left, right = calibrations["/camera/left/calibration"], calibrations["/camera/right/calibration"]
    np.testing.assert_allclose(np.reshape(left.K, (3, 3)), K)
    assert (left.width, left.height, left.frame_id, right.frame_id) == (W, H, "left_camera", "right_camera")
    assert left.P[3] == 0.0
    assert right.P[3] == pytest.approx(-F * BASELINE)  # Tx = -fx * B
    assert list(right.P[:3]) == [F, 0.0, W / 2 - 0.5]


def test_transform_tree_composes_to_the_world_poses(shard):
    path, frames, _ = shard
    trees = [FrameTransforms.FromString(m.data) for t, _, m in _messages(path) if t == "/tf"]
    for frame, tree in zip(frames, trees, strict=True):
        local = {}
        for tf in tree.transforms:
            T = np.eye(4)
            q = tf.rotation
            T[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
            T[:3, 3] = [tf.translation.x, tf.translation.y, tf.translation.z]
            local[tf.child_frame_id] = (tf.parent_frame_id, T)
        assert {c: p for c, (p, _) in local.items()} == LINK_PARENTS

        def world(name: str, local=local) -> np.ndarray:
            if name == "world":
                return np.eye(4)
            parent, T = local[name]
            return world(parent) @ T

        for link, pose in frame.link_poses.items():
            np.testing.assert_allclose(world(link), pose, atol=1e-9)


def test_joint_states_carry_names_and_exact_angles(shard):
    path, frames, _ = shard
    states = [JointStates.FromString(m.data) for t, _, m in _messages(path) if t == "/joint_states"]
    for frame, state in zip(frames, states, strict=True):
        assert [j.name for j in state.joints] == JOINT_NAMES
        np.testing.assert_array_equal(np.array([j.position for j in state.joints], dtype=np.float32), frame.joints)


def test_manifest_metadata_and_urdf_attachment(shard):
    path, _, _ = shard
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = {a.name: a for a in reader.iter_attachments()}
    header = json.loads(metadata["bodyx.manifest"]["manifest.json"])
    assert header == dict(HEADER, episode=0)
    assert attachments["robot.urdf"].data.decode() == URDF
    assert attachments["robot.urdf"].media_type == "application/xml"


def test_shard_appears_only_when_closed_and_abort_leaves_nothing(tmp_path):
    frames = synthetic_frames(episode=3, n=2)
    writer = McapShardWriter(tmp_path, ShardContext(3, HEADER, URDF, JOINT_NAMES, LINK_PARENTS))
    writer.write(frames[0])
    assert not writer.final_path.exists() and writer.tmp_path.exists()
    writer.abort()
    assert list((tmp_path / "mcap").iterdir()) == []


def test_a_link_without_a_world_pose_is_refused(tmp_path):
    frame = synthetic_frames(episode=0, n=1)[0]
    del frame.link_poses["upper_arm"]
    writer = McapShardWriter(tmp_path, ShardContext(0, HEADER, URDF, JOINT_NAMES, LINK_PARENTS))
    with pytest.raises(ValueError, match="upper_arm"):
        writer.write(frame)
    writer.abort()


# ------------------------------------------------------------------- frame source
def test_frame_source_returns_the_written_values_exactly(shard):
    path, frames, info = shard
    source = McapFrameSource(path, {"rows": info.rows, "episode": 0}, len(JOINT_NAMES))
    decoded = list(source.iter_frames(DATA_COLUMNS))
    assert len(decoded) == len(frames)
    for got, frame in zip(decoded, frames):
        assert list(got) == ["episode", "frame", *DATA_COLUMNS]
        assert (got["episode"], got["frame"], got["t_ns"]) == (frame.episode, frame.frame, frame.t_ns)
        for name in ("joints", "base_pose", "T_world_left"):
            assert got[name].dtype == np.asarray(getattr(frame, name)).dtype
            np.testing.assert_array_equal(got[name], getattr(frame, name))
        for name in ("left_rgb", "right_rgb"):
            np.testing.assert_array_equal(got[name], cv2.cvtColor(_decode(getattr(frame, name)), cv2.COLOR_BGR2RGB))
        for name in ("left_depth", "left_mask", "right_mask"):
            assert got[name].dtype == np.uint16
            np.testing.assert_array_equal(got[name], _decode(getattr(frame, name)))
    np.testing.assert_array_equal(source.joints(), np.stack([f.joints for f in frames]).astype(np.float64))
    only_mask = next(source.iter_frames(["left_mask"]))
    assert list(only_mask) == ["episode", "frame", "left_mask"]


def test_encoded_images_are_png_bytes_that_decode_to_the_same_arrays(shard):
    """Colour: the stored PNG itself; depth and masks (stored raw): a lossless PNG of them."""
    path, frames, info = shard
    source = McapFrameSource(path, {"rows": info.rows, "episode": 0}, len(JOINT_NAMES))
    encoded = list(source.iter_frames(list(IMAGE_COLUMNS), encoded=frozenset(IMAGE_COLUMNS)))
    decoded = list(source.iter_frames(list(IMAGE_COLUMNS)))
    for got, arrays, frame in zip(encoded, decoded, frames, strict=True):
        for name in IMAGE_COLUMNS:
            assert isinstance(got[name], bytes), name
            if name in ("left_rgb", "right_rgb"):
                assert got[name] == getattr(frame, name)
            image = decode_image(name, got[name])
            assert image.dtype == arrays[name].dtype, name
            np.testing.assert_array_equal(image, arrays[name], err_msg=name)


@pytest.mark.parametrize("keep", [0.999, 0.75, 0.5, 0.1, 16])
def test_a_truncated_shard_is_reported_not_half_read(shard, tmp_path, keep):
    path, frames, info = shard
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * keep) if keep < 1 else keep])
    source = McapFrameSource(cut, {"rows": info.rows, "episode": 0}, len(JOINT_NAMES))
    with pytest.raises(BodyxError, match=r"cut\.mcap: damaged or cut-short MCAP file"):
        list(source.iter_frames(DATA_COLUMNS))
    problems = McapFrameSource.check(cut, {"rows": info.rows, "episode": 0}, HEADER)
    assert len(problems) == 1 and "cut.mcap" in problems[0]


def test_a_flipped_byte_fails_the_crc(shard, tmp_path):
    path, _, info = shard
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0xFF  # inside the (single) chunk of PNG data
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(BodyxError, match="bad.mcap: damaged"):
        list(McapFrameSource(bad, {"rows": info.rows, "episode": 0}, len(JOINT_NAMES)).iter_frames(["left_rgb"]))


def test_a_row_count_other_than_the_manifests_is_refused(shard):
    path, frames, _ = shard
    source = McapFrameSource(path, {"rows": len(frames) + 1, "episode": 0}, len(JOINT_NAMES))
    with pytest.raises(BodyxError, match="has 6 messages, the manifest says 7 rows"):
        list(source.iter_frames(["joints"]))


# ------------------------------------------------------------- generated datasets
def _generate(out: Path, *args: str) -> Path:
    cmd = [sys.executable, "-m", "generate.cli", "--preset", "tiny", "--out", str(out), "--seed", "0", "--quiet", *args]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture(scope="module")
def both_formats(tmp_path_factory) -> Path:
    """A tiny dataset with every episode as Parquet and as MCAP."""
    return _generate(tmp_path_factory.mktemp("mcap") / "tiny", "--format", "parquet,mcap")


@pytest.mark.integration   # a whole command end to end
def test_generator_lists_each_mcap_shard_with_its_checksum(both_formats):
    manifest = json.loads((both_formats / "manifest.json").read_text())
    mcap = [s for s in manifest["shards"] if s["format"] == "mcap"]
    parquet = [s for s in manifest["shards"] if s["format"] == "parquet"]
    assert [s["episode"] for s in mcap] == [s["episode"] for s in parquet] and mcap
    for shard in mcap:
        path = both_formats / shard["path"]
        assert path.parent.name == "mcap" and path.suffix == ".mcap"
        assert sha256_file(path) == shard["sha256"] and path.stat().st_size == shard["bytes"]
    assert not list(both_formats.rglob("*.tmp"))
    assert verify_dataset(both_formats) == []


def test_mcap_images_are_the_parquet_images(both_formats):
    manifest = json.loads((both_formats / "manifest.json").read_text())
    shards = {s["format"]: s for s in manifest["shards"] if s["episode"] == 0}
    table = pq.read_table(both_formats / shards["parquet"]["path"], columns=list(IMAGE_TOPIC))
    by_topic: dict[str, list] = {}
    for topic, _, message in _messages(both_formats / shards["mcap"]["path"]):
        by_topic.setdefault(topic, []).append(message.data)
    for column, topic in IMAGE_TOPIC.items():
        pngs = table.column(column).to_pylist()
        assert len(by_topic[topic]) == len(pngs) == shards["parquet"]["rows"]
        for png, data in zip(pngs, by_topic[topic]):
            if FOXGLOVE[topic] == "foxglove.CompressedImage":
                assert CompressedImage.FromString(data).data == png
            else:
                image = RawImage.FromString(data)
                raw = np.frombuffer(image.data, dtype="<u2").reshape(image.height, image.width)
                np.testing.assert_array_equal(raw, _decode(png))


def test_right_mask_and_colour_masks_match_the_parquet_masks(both_formats):
    """The right mask decodes to the Parquet `right_mask` byte for byte; each colour-coded
    mask is the palette at the Parquet mask's part ids."""
    manifest = json.loads((both_formats / "manifest.json").read_text())
    shards = {s["format"]: s for s in manifest["shards"] if s["episode"] == 0}
    table = pq.read_table(both_formats / shards["parquet"]["path"], columns=["left_mask", "right_mask"])
    by_topic: dict[str, list] = {}
    for topic, _, message in _messages(both_formats / shards["mcap"]["path"]):
        by_topic.setdefault(topic, []).append(message.data)
    parts_seen = set()
    for png, data in zip(table.column("right_mask").to_pylist(), by_topic["/camera/right/mask"], strict=True):
        image = RawImage.FromString(data)
        assert (image.encoding, image.frame_id, image.width, image.height) == (
            "mono16", "right_camera", manifest["cameras"]["width"], manifest["cameras"]["height"])
        assert image.data == _decode(png).astype("<u2").tobytes()
    for column, topic in COLOUR_TOPIC.items():
        for png, data in zip(table.column(column).to_pylist(), by_topic[topic], strict=True):
            mask = _decode(png)
            parts_seen |= set(np.unique(mask).tolist())
            np.testing.assert_array_equal(_colour(data), _painted(mask))
    assert parts_seen == {0, 1, 2, 3}   # the world and every part were seen, so each colour was compared


def test_the_evaluator_reads_mcap_exactly_as_parquet(both_formats):
    _assert_mcap_reads_as_parquet(both_formats)


def _assert_mcap_reads_as_parquet(root: Path) -> None:
    """Every frame's every column and the joints, read from the MCAP shards, equal the Parquet ones."""
    parquet = Dataset.open(root, prefer_format="parquet")
    mcap = Dataset.open(root, prefer_format="mcap")
    assert {s["format"] for s in parquet.shards} == {"parquet"} and {s["format"] for s in mcap.shards} == {"mcap"}
    n = 0
    for a, b in zip(parquet.iter_frames(DATA_COLUMNS), mcap.iter_frames(DATA_COLUMNS), strict=True):
        assert list(a) == list(b)
        for name, value in a.items():
            if isinstance(value, np.ndarray):
                assert value.dtype == b[name].dtype and value.shape == b[name].shape, name
                np.testing.assert_array_equal(value, b[name], err_msg=name)
            else:
                assert value == b[name], name
        n += 1
    assert n == parquet.n_frames
    np.testing.assert_array_equal(parquet.joints(), mcap.joints())


def _single_format_copy(dataset: Path, fmt: str, parent: Path) -> Path:
    """The same dataset (same directory name) with only its `fmt` shards listed and kept."""
    copy = parent / dataset.name
    shutil.copytree(dataset, copy)
    manifest = json.loads((copy / "manifest.json").read_text())
    for shard in manifest["shards"]:
        if shard["format"] != fmt:
            (copy / shard["path"]).unlink()
    manifest["shards"] = [s for s in manifest["shards"] if s["format"] == fmt]
    (copy / "manifest.json").write_text(json.dumps(manifest))
    return copy


@pytest.mark.integration   # a whole command end to end
def test_the_ablation_of_an_mcap_dataset_equals_the_parquet_one(both_formats, tmp_path):
    from bodyx_eval.ablation import AblationSettings, run_ablation
    from bodyx_eval.table_settings import CellTableSettings

    table = CellTableSettings(("disparity", "luminance", "chroma", "edge", "match_failure"),
                              quantizer={"name": "grid", "bins": [4, 3]})
    settings = AblationSettings(table=table, normalizations=("minmax", "rank"))
    results = {}
    for fmt in ("parquet", "mcap"):
        copy = _single_format_copy(both_formats, fmt, tmp_path / fmt)
        assert {s["format"] for s in Dataset.open(copy).shards} == {fmt}
        results[fmt] = run_ablation([copy], tmp_path / f"report-{fmt}", settings, workers=1)
    a, b = results["parquet"], results["mcap"]
    assert len(a.rows) == len(b.rows) > 0
    for row_a, row_b in zip(a.rows, b.rows, strict=True):
        assert row_a.keys() == row_b.keys()
        for key, value in row_a.items():
            same = value == row_b[key] or (isinstance(value, float) and np.isnan(value) and np.isnan(row_b[key]))
            assert same, (row_a["attributes"], row_a["classifier"], key, value, row_b[key])
    (table_a,), (table_b,) = a.tables(), b.tables()
    for name in ("cell_ids", "counts", "valid_counts", "valid_variance", "within_variance", "is_body",
                 "dominant_part", "mean_patch"):
        np.testing.assert_array_equal(getattr(table_a, name), getattr(table_b, name), err_msg=name)


@pytest.mark.integration   # a whole command end to end
def test_ablate_format_reads_that_format_and_caches_a_table_per_format(both_formats, tmp_path, capsys):
    """`--format` picks the shards; a cached table records its format and is reused only
    for that format (a table from the other format under its name is rebuilt)."""
    from bodyx_eval.cells import CellTable
    from bodyx_eval.cli import main

    out = tmp_path / "report"

    def ablate(fmt: str) -> dict[str, CellTable]:
        args = ["ablate", str(both_formats), "--out", str(out), "--quantizer", '{"name": "grid", "bins": [4, 3]}',
                "--classifiers", "paper", "--figures", "none", "--format", fmt, "--attributes", "disparity",
                "luminance", "--normalization", "minmax"]
        assert main(args) == 0
        run = json.loads((out / "run.json").read_text())
        assert run["settings"]["prefer_format"] == fmt
        return {p.name: CellTable.load(p) for p in (out / "cache").glob("*.npz")}

    mcap = ablate("mcap")
    assert [t.shard_formats for t in mcap.values()] == [["mcap"]]
    (mcap_name,) = mcap
    both = ablate("parquet")
    assert len(both) == 2 and both[mcap_name].shard_formats == ["mcap"]
    (parquet_name,) = set(both) - {mcap_name}
    assert both[parquet_name].shard_formats == ["parquet"]
    np.testing.assert_array_equal(both[parquet_name].normalized(), both[mcap_name].normalized())

    mtime = (out / "cache" / mcap_name).stat().st_mtime_ns
    shutil.copy(out / "cache" / mcap_name, out / "cache" / parquet_name)
    rebuilt = ablate("parquet")
    assert rebuilt[parquet_name].shard_formats == ["parquet"]
    assert (out / "cache" / mcap_name).stat().st_mtime_ns == mtime
    capsys.readouterr()
    assert main(["ablate", str(both_formats), "--out", str(out), "--format", "hdf5"]) == 2   # run_cli: one line, no SystemExit
    assert "invalid choice: 'hdf5'" in capsys.readouterr().err


def test_rerun_imports_the_shard_as_images_pinholes_and_transforms(both_formats):
    import rerun.chunk as rc

    manifest = json.loads((both_formats / "manifest.json").read_text())
    shard = next(s for s in manifest["shards"] if s["format"] == "mcap")
    frames = shard["rows"]
    columns: dict[str, dict[str, list]] = {}
    for chunk in rc.McapReader(both_formats / shard["path"]).stream():
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        entity = columns.setdefault(chunk.entity_path, {})
        for name in batch.schema.names:
            entity.setdefault(name, []).extend(batch.column(name).to_pylist())
    for side in ("left", "right"):
        image = columns[f"/camera/{side}/image"]
        assert len(image["EncodedImage:blob"]) == frames and image["EncodedImage:media_type"][0] == ["image/png"]
        pinhole = columns[f"/camera/{side}/calibration"]
        assert len(pinhole["Pinhole:image_from_camera"]) == frames
        assert pinhole["Pinhole:parent_frame"][0] == [f"{side}_camera"]
        # rerun stores the 3x3 intrinsics column-major
        K_rerun = np.reshape(pinhole["Pinhole:image_from_camera"][0][0], (3, 3)).T
        np.testing.assert_allclose(K_rerun, manifest["cameras"]["K"], rtol=1e-6)
        assert columns[f"/camera/{side}/image"]["CoordinateFrame:frame"][0] == pinhole["Pinhole:child_frame"][0]
    for side in ("left", "right"):
        colour = columns[f"/camera/{side}/mask_colour"]
        assert len(colour["EncodedImage:blob"]) == frames and colour["EncodedImage:media_type"][0] == ["image/png"]
        assert colour["CoordinateFrame:frame"][0] == columns[f"/camera/{side}/image"]["CoordinateFrame:frame"][0]
    first_mask = next(Dataset.open(both_formats, prefer_format="parquet").iter_frames(["left_mask"]))["left_mask"]
    blob = bytes(columns["/camera/left/mask_colour"]["EncodedImage:blob"][0][0])
    np.testing.assert_array_equal(cv2.cvtColor(_decode(blob), cv2.COLOR_BGR2RGB), _painted(first_mask))
    # every timeline rerun makes of the stamps is a timestamp starting at the documented epoch
    epoch = np.datetime64("2000-01-01T00:00:00", "ns")
    for timeline in ("message_log_time", "message_publish_time", "timestamp"):
        starts = {entity: min(values[timeline]) for entity, values in columns.items() if timeline in values}
        assert set(starts) >= {"/camera/left/mask_colour", "/camera/left/image", "/camera/right/mask"}, timeline
        assert {np.datetime64(t, "ns") for t in starts.values()} == {epoch}, timeline
    tf = columns["/tf"]
    links = len(FrameTransforms.FromString(next(m.data for t, _, m in _messages(both_formats / shard["path"]) if t == "/tf")).transforms)
    assert len(tf["Transform3D:translation"]) == frames * links
    assert {"world", "left_camera", "right_camera"} <= {f for row in tf["Transform3D:parent_frame"] + tf["Transform3D:child_frame"] for f in row}
    first = next(Dataset.open(both_formats, prefer_format="parquet").iter_frames(["left_rgb"]))
    blob = bytes(columns["/camera/left/image"]["EncodedImage:blob"][0][0])
    np.testing.assert_array_equal(cv2.cvtColor(_decode(blob), cv2.COLOR_BGR2RGB), first["left_rgb"])


def test_verify_and_open_report_a_truncated_mcap_shard(both_formats, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(both_formats, copy)
    manifest = json.loads((copy / "manifest.json").read_text())
    shard = next(s for s in manifest["shards"] if s["format"] == "mcap")
    path = copy / shard["path"]
    path.write_bytes(path.read_bytes()[: shard["bytes"] // 2])
    problems = verify_dataset(copy)
    assert any(str(path) in p and "cut-short" in p for p in problems)
    with pytest.raises(BodyxError, match="sha256 differs"):
        Dataset.open(copy, prefer_format="mcap")
    # without the checksum gate the frame source itself refuses the file
    dataset = Dataset.open(copy, prefer_format="mcap", verify_checksums=False)
    with pytest.raises(BodyxError, match="damaged or cut-short MCAP"):
        list(dataset.iter_frames(["left_rgb"], episodes=[shard["episode"]]))


def test_mcap_alone_is_a_complete_dataset(tmp_path):
    out = _generate(tmp_path / "only", "--format", "mcap", "--episodes", "1", "--frames-per-episode", "6")
    manifest = json.loads((out / "manifest.json").read_text())
    assert {s["format"] for s in manifest["shards"]} == {"mcap"} and not (out / "frames").exists()
    dataset = Dataset.open(out)  # prefers Parquet, falls back to the MCAP reader
    frames = list(dataset.iter_frames(["left_rgb", "left_mask", "joints"]))
    assert len(frames) == 6 and frames[0]["left_rgb"].shape == (manifest["cameras"]["height"], manifest["cameras"]["width"], 3)
    assert verify_dataset(out) == []
    from bodyx_eval.view import build_recording

    counts = build_recording(out, tmp_path / "only.rrd", progress=False)
    assert counts["frames"] == 6 and (tmp_path / "only.rrd").is_file()


def test_the_summary_crc_is_checked(shard, tmp_path):
    path, _, info = shard
    assert summary_crc_problems(path) == []
    data = bytearray(path.read_bytes())
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)[0]
    assert 0 < summary_start < len(data) - 37
    data[summary_start + 20] ^= 0x01      # one bit inside the summary section
    bad = tmp_path / "summary.mcap"
    bad.write_bytes(bytes(data))
    problems = McapFrameSource.check(bad, {"rows": info.rows, "episode": 0}, HEADER)
    assert any("summary.mcap: the summary section fails its CRC" in p for p in problems), problems


# ------------------------------------------- the contract checked as frames are read
def _jpeg(image: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".jpg", image)
    assert ok
    return data.tobytes()


def _label_9(frame: EncodedFrame) -> bytes:
    mask = _decode(frame.left_mask).copy()
    mask[0, :3] = 9   # no part has 9 (HEADER's parts are 1 and 2)
    return _png(mask)


_RGB = f"expected a {W}x{H} PNG of uint8 (3 channels)"
MCAP_DAMAGES = {
    "rgb_jpeg": ("left_rgb", lambda f: _jpeg(_decode(f.left_rgb)), f"{_RGB}, got JPEG bytes"),
    "rgb_small": ("right_rgb", lambda f: _png(np.zeros((H, W - 1, 3), np.uint8)),
                  f"{_RGB}, got a {W - 1}x{H} PNG of uint8 (3 channels)"),
    "depth_small": ("left_depth", lambda f: _png(np.zeros((H - 1, W), np.uint16)),
                    f"expected a {W}x{H} 16UC1 RawImage of uint16 (1 channel), "
                    f"got a {W}x{H - 1} 16UC1 RawImage of uint16 (1 channel)"),
    "mask_label_9": ("left_mask", _label_9,
                     "expected mask values 0, 1, 2 (0 = world, the rest robot.parts keys), got 9 (3 px)"),
}


@pytest.mark.parametrize("case", sorted(MCAP_DAMAGES))
def test_every_mcap_image_is_checked_against_the_contract_as_it_is_decoded(tmp_path, case):
    from dataclasses import replace

    from bodyx_eval.readers.base import ImageContract

    column, damage, said = MCAP_DAMAGES[case]
    frames = synthetic_frames(episode=0, n=6)
    frames[3] = replace(frames[3], **{column: damage(frames[3])})
    info = write_shard(tmp_path, frames)
    path, shard = tmp_path / info.path, {"rows": info.rows, "episode": 0}
    line = f"{path}: episode 0 frame 3 column {column}: {said}"
    source = McapFrameSource(path, shard, len(JOINT_NAMES), ImageContract.from_manifest(HEADER))
    with pytest.raises(BodyxError) as exc:
        list(source.iter_frames([column]))
    assert str(exc.value) == line
    assert McapFrameSource.check(path, shard, HEADER) == []          # frame 0 is sound
    assert McapFrameSource.deep_check(path, shard, HEADER, 10) == [line]


def test_an_mcap_shard_of_another_episode_is_refused_by_its_frame_records(shard):
    path, frames, info = shard
    listed_as = {"rows": info.rows, "episode": 1}            # the manifest says episode 1; the file holds 0
    line = f"{path}: episode 0 frame 0 column episode: expected 1 (the manifest's episode for this shard), got 0"
    source = McapFrameSource(path, listed_as, len(JOINT_NAMES))
    with pytest.raises(BodyxError) as exc:
        list(source.iter_frames(["left_rgb"]))
    assert str(exc.value) == line
    with pytest.raises(BodyxError) as exc:
        source.joints()
    assert str(exc.value) == line
    problems = McapFrameSource.check(path, listed_as, HEADER)
    assert f"{path}: metadata 'bodyx.manifest' episode is 0, the manifest's shard says 1" in problems
    assert line in problems


def _records(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, length) of the data section's records, walked by hand."""
    records, offset = [], 8
    while True:
        opcode, length = struct.unpack_from("<BQ", data, offset)
        records.append((offset, opcode, length))
        if opcode == 0x0F:   # DataEnd
            return records
        offset += 9 + length


def _length(opcode: int, change: int):
    def damage(data: bytearray) -> None:
        offset, _, length = next(r for r in _records(bytes(data)) if r[1] == opcode)
        struct.pack_into("<Q", data, offset + 1, length + change)
    return damage


def _flip_message_index(data: bytearray) -> None:
    offset = next(r for r in _records(bytes(data)) if r[1] == 0x07)[0]
    for k in range(offset + 9, offset + 13):
        data[k] ^= 0xFF


DATA_SECTION_DAMAGES = {
    "header_length": _length(0x01, 3),
    "header_opcode": lambda data: data.__setitem__(8, 0x55),
    "chunk_length_short": _length(0x06, -5),
    "chunk_length_long": _length(0x06, 1000),
    "message_index_length": _length(0x07, 7),
    "message_index_body": _flip_message_index,
}


@pytest.mark.parametrize("case", sorted(DATA_SECTION_DAMAGES))
def test_deep_verify_reads_every_mcap_record_like_mcaps_stream_reader(shard, tmp_path, case):
    """Damage in the data section that the seeking reader never reads (the header, a
    chunk's record length, a message index): mcap's own StreamReader fails on the file,
    so `--deep` must too, in one line naming it."""
    path, _, info = shard
    data = bytearray(path.read_bytes())
    DATA_SECTION_DAMAGES[case](data)
    bad = tmp_path / f"{case}.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(Exception), open(bad, "rb") as f:   # the damage is real: mcap itself refuses the file
        for _ in StreamReader(f, skip_magic=False, validate_crcs=True).records:
            pass
    problems = McapFrameSource.deep_check(bad, {"rows": info.rows, "episode": 0}, HEADER, 10)
    assert len(problems) == 1 and problems[0].startswith(f"{bad}: damaged MCAP record"), problems
    assert "mcap's StreamReader" in problems[0] and "\n" not in problems[0]


def test_verify_deep_finds_a_resealed_mcap_data_section_damage(both_formats, tmp_path):
    copy = Path(shutil.copytree(both_formats, tmp_path / "copy"))
    manifest = json.loads((copy / "manifest.json").read_text())
    index, entry = next((i, s) for i, s in enumerate(manifest["shards"]) if s["format"] == "mcap")
    path = copy / entry["path"]
    data = bytearray(path.read_bytes())
    _length(0x06, -5)(data)
    path.write_bytes(bytes(data))
    manifest["shards"][index].update(sha256=sha256_file(path), bytes=path.stat().st_size)
    (copy / "manifest.json").write_text(json.dumps(manifest))
    problems = verify_dataset(copy, deep=True)
    assert len(problems) == 1 and problems[0].startswith(f"{path}: damaged MCAP record"), problems


# ------------------------------------- colour-coded masks and the time base, verified
def _rewrite(path: Path, out: Path, change, drop: frozenset[str] = frozenset(), metadata=None) -> None:
    """A copy of an MCAP file, record for record, with `change(topic, message)` -> (log_time,
    publish_time, data) applied to every message: a real file holding one real defect.
    Channels on the `drop` topics are left out with their messages; `metadata(name, dict)`,
    if given, gives each metadata record's new content."""
    from mcap.writer import CompressionType, Writer

    with open(path, "rb") as f, open(out, "wb") as g:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        writer = Writer(g, compression=CompressionType.ZSTD)
        writer.start(profile="", library="test")
        schemas = {i: writer.register_schema(s.name, s.encoding, s.data) for i, s in summary.schemas.items()}
        channels = {i: writer.register_channel(c.topic, c.message_encoding, schemas[c.schema_id], c.metadata)
                    for i, c in summary.channels.items() if c.topic not in drop}
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, metadata(record.name, record.metadata) if metadata else record.metadata)
        for a in reader.iter_attachments():
            writer.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        for _, channel, message in reader.iter_messages(log_time_order=False):
            if channel.topic in drop:
                continue
            log_time, publish_time, data = change(channel.topic, message)
            writer.add_message(channels[channel.id], log_time, data, publish_time, message.sequence)
        writer.finish()


def _one_pixel_off(topic: str, frame: int):
    def change(t, m):
        if t != topic or m.sequence != frame:
            return m.log_time, m.publish_time, m.data
        image = CompressedImage.FromString(m.data)
        bgr = _decode(image.data).copy()
        bgr[2, 5] = (255, 255, 255)
        image.data = _png(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        return m.log_time, m.publish_time, image.SerializeToString()
    return change


@pytest.mark.parametrize("frame", [0, 3])
def test_verify_checks_the_colour_masks_against_the_exact_masks(shard, tmp_path, frame):
    """The first frame's colour masks in `check`, every frame's in `deep_check`; a frame's
    values never come from them, so reading frames is unaffected."""
    path, frames, info = shard
    bad = tmp_path / "colour.mcap"
    _rewrite(path, bad, _one_pixel_off("/camera/right/mask_colour", frame))
    listed = {"rows": info.rows, "episode": 0}
    mask = int(_decode(frames[frame].right_mask)[2, 5])
    line = (f"{bad}: episode 0 frame {frame} topic /camera/right/mask_colour: 1 px are not the colour of the exact "
            f"mask's part (bodyx.contract.mask_colour), the first at x=5 y=2: (255, 255, 255) for mask value "
            f"{mask}, expected {PALETTE[mask]}")
    assert McapFrameSource.check(bad, listed, HEADER) == ([line] if frame == 0 else [])
    assert McapFrameSource.deep_check(bad, listed, HEADER, 10) == [line]
    source = McapFrameSource(bad, listed, len(JOINT_NAMES))
    for got, want in zip(source.iter_frames(DATA_COLUMNS), McapFrameSource(path, listed, len(JOINT_NAMES)).iter_frames(DATA_COLUMNS), strict=True):
        for name in DATA_COLUMNS:
            np.testing.assert_array_equal(got[name], want[name])
    # the untouched shard passes both
    assert McapFrameSource.check(path, listed, HEADER) == [] and McapFrameSource.deep_check(path, listed, HEADER, 10) == []


def test_verify_checks_the_time_base(shard, tmp_path):
    """Stamps of t_ns alone (no epoch) from frame 2 on: `check` names the frame and the
    documented stamp."""
    path, frames, info = shard
    bad = tmp_path / "time.mcap"
    _rewrite(path, bad, lambda t, m: (m.log_time - EPOCH_NS, m.publish_time - EPOCH_NS, m.data)
             if m.sequence >= 2 else (m.log_time, m.publish_time, m.data))
    t = frames[2].t_ns
    assert McapFrameSource.check(bad, {"rows": info.rows, "episode": 0}, HEADER) == [
        f"{bad}: episode 0 frame 2: log time {t} and publish time {t}, expected {EPOCH_NS + t} "
        f"({EPOCH_NS} + t_ns {t}, schema 1.1: docs/DATASET.md, MCAP time base)"]


def test_the_documented_palette_and_epoch_are_the_contracts():
    """docs/DATASET.md states the colours and the epoch the writer uses (and this file tests)."""
    doc = (Path(__file__).resolve().parents[1] / "docs" / "DATASET.md").read_text()
    section = doc[doc.index("## MCAP shards"):]
    documented = {0: tuple(map(int, re.search(r"0 \(world\)\s+`\((\d+), (\d+), (\d+)\)`", section).groups()))}
    for k, rgb in re.findall(r"part (\d)\s+`\((\d+, \d+, \d+)\)`", section):
        documented[int(k)] = tuple(map(int, rgb.split(", ")))
    assert documented == PALETTE == {k: contract.mask_colour(k) for k in PALETTE}
    assert contract.MCAP_EPOCH_NS == EPOCH_NS and contract.mcap_time(5) == EPOCH_NS + 5
    assert f"`{EPOCH_NS} + t_ns`" in section and "2000-01-01T00:00:00Z" in section


# ------------------------------------------------------------------ schema versions
COLOUR_TOPICS = frozenset(COLOUR_TOPIC.values())
PROTOBUF = {"foxglove.CompressedImage": CompressedImage, "foxglove.RawImage": RawImage,
            "foxglove.CameraCalibration": CameraCalibration, "foxglove.FrameTransforms": FrameTransforms,
            "foxglove.JointStates": JointStates}


def _shift_stamps(message, delta_ns: int) -> None:
    """Every protobuf Timestamp inside `message` (the header stamps) moved by `delta_ns`."""
    for field, value in message.ListFields():
        if field.message_type is None:
            continue
        for item in (value if field.is_repeated else [value]):
            if field.message_type.full_name == "google.protobuf.Timestamp":
                item.FromNanoseconds(item.ToNanoseconds() + delta_ns)
            else:
                _shift_stamps(item, delta_ns)


def _schema_1_0_message(topic: str, message):
    """A message as schema 1.0 wrote it: log time, publish time and header stamp `t_ns`."""
    data = message.data
    if topic in FOXGLOVE and FOXGLOVE[topic] in PROTOBUF:
        decoded = PROTOBUF[FOXGLOVE[topic]].FromString(data)
        _shift_stamps(decoded, -EPOCH_NS)
        data = decoded.SerializeToString()
    return message.log_time - EPOCH_NS, message.publish_time - EPOCH_NS, data


def _declared(version: str):
    def metadata(name: str, record: dict[str, str]) -> dict[str, str]:
        if name != contract.MANIFEST_METADATA:
            return record
        header = json.loads(record["manifest.json"])
        return {**record, "manifest.json": json.dumps({**header, "schema_version": version})}
    return metadata


def _with_schema_1_0_mcap(dataset: Path, out: Path, declared: str) -> Path:
    """A copy of a generated dataset whose MCAP shards are laid out as schema 1.0 wrote them
    (no colour-coded mask channels; every stamp `t_ns` itself), everything declared
    schema `declared`: the manifest, each MCAP shard's embedded manifest and each Parquet
    shard's schema metadata; every shard rewritten is resealed (sha256, bytes)."""
    copy = Path(shutil.copytree(dataset, out))
    manifest = json.loads((copy / "manifest.json").read_text())
    key = contract.PARQUET_SCHEMA_METADATA_KEY.encode()
    for entry in manifest["shards"]:
        path = copy / entry["path"]
        if entry["format"] == "mcap":
            _rewrite(dataset / entry["path"], path, _schema_1_0_message, drop=COLOUR_TOPICS,
                     metadata=_declared(declared))
        else:
            table = pq.read_table(path)
            if table.schema.metadata[key] == declared.encode():
                continue
            pq.write_table(table.replace_schema_metadata({**table.schema.metadata, key: declared.encode()}), path,
                           write_page_checksum=True)
        entry.update(sha256=sha256_file(path), bytes=path.stat().st_size)
    manifest["schema_version"] = declared
    (copy / "manifest.json").write_text(json.dumps(manifest))
    return copy


def _verify_cli(root: Path, *options: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "bodyx_eval.cli", "verify", str(root), "--no-progress", *options],
                          capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def one_episode(tmp_path_factory) -> Path:
    """A freshly generated tiny dataset of one episode, as Parquet and as MCAP (schema 1.1)."""
    return _generate(tmp_path_factory.mktemp("versions") / "tiny", "--format", "parquet,mcap", "--episodes", "1")


@pytest.fixture(scope="module")
def schema_1_0(one_episode, tmp_path_factory) -> Path:
    """`one_episode` as the release before schema 1.1 wrote it."""
    return _with_schema_1_0_mcap(one_episode, tmp_path_factory.mktemp("schema-1.0") / "tiny", "1.0")


def _mcap_entry(root: Path) -> dict:
    return next(s for s in json.loads((root / "manifest.json").read_text())["shards"] if s["format"] == "mcap")


def test_a_new_dataset_says_schema_1_1_everywhere(one_episode):
    """A PNG dataset (MCAP's only codec) is written under 1.1, the newest version it needs."""
    manifest = json.loads((one_episode / "manifest.json").read_text())
    assert manifest["schema_version"] == contract.dataset_schema_version("png") == "1.1"
    assert read_shard_manifest(one_episode / _mcap_entry(one_episode)["path"])["schema_version"] == "1.1"
    parquet = next(s for s in manifest["shards"] if s["format"] == "parquet")
    assert pq.read_schema(one_episode / parquet["path"]).metadata[b"bodyx.schema_version"] == b"1.1"


def test_a_schema_1_0_dataset_is_what_that_release_wrote(schema_1_0, one_episode):
    """The rewrite under the next tests is real: no colour-coded mask channel, every log
    time, publish time and header stamp below the epoch, the same frames otherwise."""
    path = schema_1_0 / _mcap_entry(schema_1_0)["path"]
    messages = _messages(path)
    assert {topic for topic, _, _ in messages} == set(contract.mcap_layout("1.0").schemas)
    assert not COLOUR_TOPICS & {topic for topic, _, _ in messages}
    assert all(m.log_time == m.publish_time < EPOCH_NS for _, _, m in messages)
    image = CompressedImage.FromString(next(m.data for t, _, m in messages if t == "/camera/left/image"))
    assert image.timestamp.ToNanoseconds() < EPOCH_NS
    new = _messages(one_episode / _mcap_entry(one_episode)["path"])
    assert len(new) == len(messages) + 2 * _mcap_entry(schema_1_0)["rows"]
    assert sorted(m.log_time for t, _, m in messages) == sorted(m.log_time - EPOCH_NS for t, _, m in new
                                                               if t not in COLOUR_TOPICS)


@pytest.mark.parametrize("deep", [False, True])
def test_a_schema_1_0_dataset_stays_valid(schema_1_0, deep):
    assert verify_dataset(schema_1_0, deep=deep) == []
    done = _verify_cli(schema_1_0, *(["--deep"] if deep else []))
    assert done.returncode == 0 and done.stdout.splitlines()[0] == f"{schema_1_0}: OK (1 episodes, 40 frames)", \
        done.stdout + done.stderr


def test_a_schema_1_0_dataset_reads_as_its_parquet_shards(schema_1_0):
    _assert_mcap_reads_as_parquet(schema_1_0)


def test_the_same_shard_declared_1_1_fails_verify_naming_the_missing_topic(one_episode, tmp_path):
    declared = _with_schema_1_0_mcap(one_episode, tmp_path / "tiny", "1.1")
    path = declared / _mcap_entry(declared)["path"]
    line = f"{path}: no '/camera/left/mask_colour' channel (docs/DATASET.md)"
    assert verify_dataset(declared) == [line]
    done = _verify_cli(declared)
    assert done.returncode == 1 and done.stdout.splitlines() == [line, f"{declared}: 1 problem(s)"], done.stdout


def test_a_schema_1_0_shard_is_checked_on_its_own_time_base(tmp_path):
    """A 1.0 manifest's shard must be stamped `t_ns` itself: one stamped after the epoch
    (as 1.1 writes) fails, naming the frame and the 1.0 stamp; its colour masks are not required."""
    header = {**HEADER, "schema_version": "1.0"}
    frames = synthetic_frames(episode=0, n=4)
    info = write_shard(tmp_path, frames, header=header)
    t = frames[0].t_ns
    assert McapFrameSource.check(tmp_path / info.path, {"rows": info.rows, "episode": 0}, header) == [
        f"{tmp_path / info.path}: episode 0 frame 0: log time {EPOCH_NS + t} and publish time {EPOCH_NS + t}, "
        f"expected {t} (0 + t_ns {t}, schema 1.0: docs/DATASET.md, MCAP time base)"]


def test_mcap_layouts_follow_the_schema_version():
    current = contract.mcap_layout(contract.SCHEMA_VERSION)
    assert current.schemas == contract.MCAP_SCHEMAS and current.epoch_ns == EPOCH_NS
    assert set(current.mask_colour_topics.values()) == set(contract.MASK_COLOUR_TOPICS.values())
    old = contract.mcap_layout("1.0")
    assert set(old.schemas) == set(contract.MCAP_SCHEMAS) - COLOUR_TOPICS and not old.mask_colour_topics
    assert old.epoch_ns == 0 and old.time(7) == 7 and current.time(7) == contract.mcap_time(7)
    assert contract.mcap_layout("1.10") == contract.mcap_layout("1.7") == current   # a newer minor: the newest known
    assert contract.mcap_layout(None) == current


def test_the_cell_table_key_does_not_depend_on_the_schema_version(schema_1_0):
    """Cached cell tables of a dataset stay valid across minor versions: the key is the data
    (shard checksums, config, seed), the settings and the code, not the schema version."""
    from bodyx_eval.cells import cell_table_key
    from bodyx_eval.table_settings import CellTableSettings

    manifest = json.loads((schema_1_0 / "manifest.json").read_text())
    settings = CellTableSettings(("disparity", "luminance"), quantizer={"name": "grid", "bins": [4, 3]})
    keys = {v: cell_table_key({**manifest, "schema_version": v}, ["mcap"], settings) for v in ("1.0", "1.1", "1.7")}
    assert len(set(keys.values())) == 1, keys
    resealed = json.loads(json.dumps(manifest))
    next(s for s in resealed["shards"] if s["format"] == "mcap")["sha256"] = "0" * 64
    assert cell_table_key(resealed, ["mcap"], settings) != keys["1.0"]   # the key does see the data
