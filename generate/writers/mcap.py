"""MCAP shards: the same frames as the Parquet ones, for Foxglove and rerun.

Images, calibrations, the transform tree and the joint states use the Protobuf Foxglove
schemas, because those are what Foxglove and rerun's MCAP importer turn into images,
pinholes and transforms (JSON channels reach rerun only as raw blobs). The colour images
are the very PNG bytes of the Parquet shard (`CompressedImage`); depth and masks are
16-bit single-channel `RawImage`s (decoded from the same PNGs), because Foxglove can
colour-map raw 16-bit images but shows a 16-bit PNG only through an 8-bit browser
decode, where mm depth turns dark and part labels 1..3 turn black. Either way a reader
gets arrays identical to the Parquet ones. Part labels 0..3 are near-black in any grey
view, so each mask also gets a colour-coded copy for people: an 8-bit RGB PNG
`CompressedImage` with `bodyx.contract.mask_colour` at every pixel (no Foxglove schema
is a segmentation image). The few
exact numbers the evaluator needs and no Foxglove schema carries bit-for-bit (the
float64 camera pose, the base pose) travel in one small JSON channel, `/bodyx/frame`;
the joint angles are exact in `JointStates` (float64 holds every float32).

Every topic gets exactly one message per frame, all stamped with `mcap_time(t_ns)` (log
time, publish time and header stamp: the frame's `t_ns` after the contract's fixed epoch,
which rerun and Foxglove show as a date whose time of day is the time into the episode)
and with `sequence = frame`, so a reader can group the messages of one frame without
relying on the order within a timestamp.
Chunks are zstd-compressed and every CRC (chunks, data section, summary) is written.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import IO, Any

import cv2
import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.JointState_pb2 import JointState
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema

from bodyx.contract import (
    CALIBRATION_TOPICS,
    FRAME_RECORD_SCHEMA,
    FRAME_TOPIC,
    IMAGE_TOPICS,
    JOINTS_TOPIC,
    LEFT_FRAME,
    MANIFEST_METADATA,
    MASK_COLOUR_TOPICS,
    RIGHT_FRAME,
    TF_TOPIC,
    URDF_ATTACHMENT,
    WORLD_FRAME,
    mask_colour,
    mcap_time,
)
from generate import __version__
from generate.writers.base import WRITERS, EncodedFrame, ShardContext, ShardWriter

CHUNK_BYTES = 4 << 20  # a few frames of PNGs per chunk: fewer, better-compressed chunks


@WRITERS.register
class McapShardWriter(ShardWriter):
    """One episode as one MCAP file (Foxglove Protobuf schemas, zstd chunks, CRCs)."""

    format = "mcap"

    def __init__(self, root: Path, context: ShardContext) -> None:
        super().__init__(root, context)
        self._calibrations = _calibrations(context.manifest_header["cameras"])  # before any file exists
        self._file: IO[bytes] | None = open(self.tmp_path, "wb")
        self._writer = Writer(
            self._file,
            chunk_size=CHUNK_BYTES,
            compression=CompressionType.ZSTD,
            enable_crcs=True,
            enable_data_crcs=True,
        )
        self._writer.start(profile="", library=f"bodyx-generate/{__version__}")
        self._channels = self._register_channels()
        header = dict(context.manifest_header, episode=context.episode)
        self._writer.add_metadata(MANIFEST_METADATA, {"manifest.json": json.dumps(header, sort_keys=True)})
        self._writer.add_attachment(
            create_time=0,
            log_time=0,
            name=URDF_ATTACHMENT,
            media_type="application/xml",
            data=context.urdf_text.encode("utf-8"),
        )

    def _register_channels(self) -> dict[str, int]:
        schemas: dict[type, int] = {}

        def channel(topic: str, message_class: type) -> int:
            if message_class not in schemas:
                schemas[message_class] = register_schema(self._writer, message_class)
            return self._writer.register_channel(
                topic=topic, message_encoding=MessageEncoding.Protobuf, schema_id=schemas[message_class]
            )

        channels = {
            t.topic: channel(t.topic, CompressedImage if t.encoding == "png" else RawImage)
            for t in IMAGE_TOPICS.values()
        }
        channels.update({t.topic: channel(t.topic, CompressedImage) for t in MASK_COLOUR_TOPICS.values()})
        channels.update({topic: channel(topic, CameraCalibration) for topic in CALIBRATION_TOPICS.values()})
        channels[TF_TOPIC] = channel(TF_TOPIC, FrameTransforms)
        channels[JOINTS_TOPIC] = channel(JOINTS_TOPIC, JointStates)
        json_schema = self._writer.register_schema(
            name="bodyx.Frame",
            encoding=SchemaEncoding.JSONSchema,
            data=json.dumps(FRAME_RECORD_SCHEMA).encode(),
        )
        channels[FRAME_TOPIC] = self._writer.register_channel(
            topic=FRAME_TOPIC, message_encoding=MessageEncoding.JSON, schema_id=json_schema
        )
        return channels

    def write(self, frame: EncodedFrame) -> None:
        time_ns = mcap_time(frame.t_ns)
        stamp = _timestamp(time_ns)

        def put(topic: str, data: bytes) -> None:
            self._writer.add_message(
                channel_id=self._channels[topic],
                log_time=time_ns,
                publish_time=time_ns,
                sequence=frame.frame,
                data=data,
            )

        for column, t in IMAGE_TOPICS.items():
            put(t.topic, _image_message(getattr(frame, column), t.frame_id, t.encoding, stamp).SerializeToString())
        for column, t in MASK_COLOUR_TOPICS.items():
            put(t.topic, _colour_mask_message(getattr(frame, column), t.frame_id, stamp).SerializeToString())
        for frame_id, topic in CALIBRATION_TOPICS.items():
            calibration = CameraCalibration()
            calibration.CopyFrom(self._calibrations[frame_id])
            calibration.timestamp.CopyFrom(stamp)
            put(topic, calibration.SerializeToString())
        put(TF_TOPIC, self._transforms(frame, stamp).SerializeToString())
        joints = JointStates(
            timestamp=stamp,
            joints=[
                JointState(name=name, position=float(q))
                for name, q in zip(self.context.joint_names, frame.joints, strict=True)
            ],
        )
        put(JOINTS_TOPIC, joints.SerializeToString())
        put(FRAME_TOPIC, json.dumps(_frame_record(frame)).encode())
        self.rows += 1

    def _transforms(self, frame: EncodedFrame, stamp: Timestamp) -> FrameTransforms:
        """Parent-relative transforms from the world poses, one per link of the tree."""
        from scipy.spatial.transform import Rotation   # here: `writers()` imports this module for every format

        poses = {name: np.asarray(T, dtype=np.float64).reshape(4, 4) for name, T in frame.link_poses.items()}
        poses[WORLD_FRAME] = np.eye(4)
        transforms = []
        for child, parent in self.context.link_parents.items():
            if child not in poses or parent not in poses:
                missing = child if child not in poses else parent
                raise ValueError(f"episode {frame.episode} frame {frame.frame}: no world pose for link {missing!r}")
            relative = np.linalg.solve(poses[parent], poses[child])
            x, y, z, w = Rotation.from_matrix(relative[:3, :3]).as_quat()
            transforms.append(
                FrameTransform(
                    timestamp=stamp,
                    parent_frame_id=parent,
                    child_frame_id=child,
                    translation=Vector3(x=relative[0, 3], y=relative[1, 3], z=relative[2, 3]),
                    rotation=Quaternion(x=x, y=y, z=z, w=w),
                )
            )
        return FrameTransforms(transforms=transforms)

    def _finish(self) -> None:
        if self._file is None:
            return
        try:
            self._writer.finish()
        finally:
            self._file.close()
            self._file = None


def _timestamp(t_ns: int) -> Timestamp:
    return Timestamp(seconds=t_ns // 1_000_000_000, nanos=t_ns % 1_000_000_000)


def _png16(png: bytes, what: str) -> np.ndarray:
    pixels = cv2.imdecode(np.frombuffer(png, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if pixels is None or pixels.dtype != np.uint16 or pixels.ndim != 2:
        raise ValueError(f"{what}: expected a 16-bit single-channel PNG")
    return pixels


def _image_message(png: bytes, frame_id: str, encoding: str, stamp: Timestamp) -> CompressedImage | RawImage:
    if encoding == "png":
        return CompressedImage(timestamp=stamp, frame_id=frame_id, data=png, format="png")
    pixels = np.ascontiguousarray(_png16(png, f"{frame_id} {encoding}"), dtype="<u2")
    return RawImage(
        timestamp=stamp,
        frame_id=frame_id,
        width=pixels.shape[1],
        height=pixels.shape[0],
        encoding=encoding,
        step=pixels.strides[0],
        data=pixels.tobytes(),
    )


def colour_mask(mask: np.ndarray) -> np.ndarray:
    """An HxW mask of part labels as an HxWx3 uint8 RGB image, `mask_colour` per pixel."""
    lut = np.array([mask_colour(label) for label in range(int(mask.max(initial=0)) + 1)], dtype=np.uint8)
    return lut[mask]


def _colour_mask_message(png: bytes, frame_id: str, stamp: Timestamp) -> CompressedImage:
    """The colour-coded copy of a mask, an 8-bit RGB PNG (zlib's default level: a few
    flat colours compress to a few hundred bytes either way)."""
    rgb = colour_mask(_png16(png, f"{frame_id} mask"))
    ok, data = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError(f"{frame_id} mask: cv2.imencode failed on its colour-coded copy")
    return CompressedImage(timestamp=stamp, frame_id=frame_id, data=data.tobytes(), format="png")


def _frame_record(frame: EncodedFrame) -> dict[str, Any]:
    # Python floats print with the shortest repr that round-trips, so float32 and
    # float64 values come back bit-identical.
    return {
        "episode": int(frame.episode),
        "frame": int(frame.frame),
        "t_ns": int(frame.t_ns),
        "base_pose": [float(v) for v in np.asarray(frame.base_pose, dtype=np.float32)],
        "T_world_left": [float(v) for v in np.asarray(frame.T_world_left, dtype=np.float64).ravel()],
    }


def _calibrations(cameras: dict[str, Any]) -> dict[str, CameraCalibration]:
    """Rectified stereo calibrations in the ROS/Foxglove convention.

    Both cameras share K and R = I; the right camera's projection carries
    Tx = -fx * baseline, so a consumer can recover the baseline from P alone.
    """
    K = np.asarray(cameras["K"], dtype=np.float64).reshape(3, 3)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    baseline = float(cameras["baseline"])

    def calibration(frame_id: str, tx: float) -> CameraCalibration:
        return CameraCalibration(
            frame_id=frame_id,
            width=int(cameras["width"]),
            height=int(cameras["height"]),
            distortion_model="plumb_bob",
            D=[0.0] * 5,
            K=K.ravel().tolist(),
            R=np.eye(3).ravel().tolist(),
            P=[fx, 0.0, cx, tx, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        )

    return {LEFT_FRAME: calibration(LEFT_FRAME, 0.0), RIGHT_FRAME: calibration(RIGHT_FRAME, -fx * baseline)}
