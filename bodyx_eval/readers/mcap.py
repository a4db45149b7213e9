"""MCAP shards as a frame source: the same frames, decoded exactly as from Parquet.

The shard layout (topics, Foxglove schemas, the `/bodyx/frame` JSON record) is part of
the dataset contract (docs/DATASET.md, `bodyx.contract`), shared with the writer. Colour images are the Parquet PNG bytes (decoded by the
same `decode_image`); depth and masks are raw 16-bit images; joint angles come from
`JointStates` (float64 holds every float32 exactly); the float64 camera pose and the
base pose come from the JSON record. So every decoded array equals the Parquet one.
Asked for `encoded` images, colour comes back as the stored PNG bytes and the raw depth
and masks are PNG-encoded (lossless, so they decode to the same arrays as Parquet's).

A damaged file is an input error, never a short read: CRCs are validated, the message
count of every topic must equal the manifest's rows, every frame must carry every topic
it was asked for, and a file cut short (no footer, a torn chunk) raises `BodyxError`.
Every frame's `/bodyx/frame` record must carry the manifest's episode for the shard and
its own frame index, and every image is checked against the contract as it is decoded
(`bodyx_eval.readers.base`), as from Parquet. The colour-coded masks are for people and
never a frame's value (labels come from the exact masks only); `verify` decodes them and
checks each against its exact mask (`mask_colour` at every pixel): the first frame's, and
with `--deep` every frame's. `verify` also checks the time base: every message of the
frame record and joint topics stamped with its frame's time (log and publish time).
Both checks follow the manifest's schema version (`bodyx.contract.mcap_layout`): a shard
of a version before the colour-coded masks has none and is stamped `t_ns` itself.
`verify --deep` also reads every record of the file in order with mcap's `StreamReader`
(data section CRC, message indexes, the records the seeking reader skips) and decodes
every message of every topic.
"""
from __future__ import annotations

import json
import struct
import zlib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.message import DecodeError
from mcap.exceptions import McapError
from mcap.reader import McapReader, make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import CRCValidationError, StreamReader
from zstandard import ZstdError

from bodyx.contract import (
    FRAME_TOPIC,
    IMAGE_COLUMNS,
    IMAGE_TOPICS,
    JOINTS_TOPIC,
    MANIFEST_METADATA,
    MASK_COLOUR_TOPICS,
    MCAP_SCHEMAS,
    PNG_SIGNATURE,
    RECORD_COLUMNS,
    URDF_ATTACHMENT,
    McapLayout,
    mask_colour,
    mcap_layout,
)
from bodyx.contract import column as contract_column
from bodyx_eval.errors import BodyxError
from bodyx_eval.readers import READERS
from bodyx_eval.readers.base import (
    FrameSource,
    ImageContract,
    check_episode,
    check_image,
    check_png,
    decode_image,
    first_line,
    frame_where,
)

# What a damaged MCAP raises inside the mcap library: its own errors, struct errors from
# a record cut in half, CRC mismatches, torn zstd chunks, torn protobuf messages, and
# OSError from seeking to a footer before the start of a file shorter than one.
_DAMAGE = (McapError, struct.error, CRCValidationError, ZstdError, DecodeError, EOFError, OSError)
# How `_messages` names a colour-coded mask's topic: never a column, so never a frame's value.
_COLOUR_KEYS = {f"{column}_colour": column for column in MASK_COLOUR_TOPICS}


@READERS.register
class McapFrameSource(FrameSource):
    """One MCAP shard; reads only the topics of the requested columns."""

    format = "mcap"

    def iter_frames(self, columns: Sequence[str], encoded: frozenset[str] = frozenset()) -> Iterator[dict[str, Any]]:
        wanted = list(dict.fromkeys(["episode", "frame", *columns]))
        topics = {FRAME_TOPIC: "_record"}
        if "joints" in wanted:
            topics[JOINTS_TOPIC] = "joints"
        topics.update({IMAGE_TOPICS[c].topic: c for c in wanted if c in IMAGE_TOPICS})
        for parts in self._messages(topics, encoded):
            record = parts.pop("_record")
            frame = {name: _record_value(name, record) for name in wanted if name in RECORD_COLUMNS}
            frame.update(parts)
            yield {name: frame[name] for name in wanted}

    def joints(self) -> np.ndarray:
        """The joint angles of every frame; the frame records are read too, so that each
        frame's episode is checked against the manifest's."""
        rows = [parts["joints"] for parts in self._messages({FRAME_TOPIC: "_record", JOINTS_TOPIC: "joints"})]
        return np.stack(rows).astype(np.float64) if rows else np.zeros((0, self.n_joints))

    @classmethod
    def check(cls, path: Path, shard: dict[str, Any], manifest: dict[str, Any]) -> list[str]:
        """The summary section's CRC, channels and schemas, the embedded manifest and URDF,
        every chunk's CRC (by reading every frame record), frame order, the time base and
        the first frame's images and colour-coded masks, as the manifest's schema version
        lays a shard out."""
        layout = mcap_layout(manifest.get("schema_version"))
        source = cls(path, shard, len(manifest.get("robot", {}).get("joints", [])),
                     ImageContract.from_manifest(manifest))
        problems: list[str] = summary_crc_problems(path)
        if problems:
            return problems   # cut short or a damaged index: every later check would say so again
        try:
            with open(path, "rb") as f:
                reader = make_reader(f, validate_crcs=True)
                _check_channels(path, reader, layout.schemas, int(shard["rows"]))
                if URDF_ATTACHMENT not in {a.name for a in reader.iter_attachments()}:
                    problems.append(f"{path}: no {URDF_ATTACHMENT!r} attachment")
            header = read_shard_manifest(path)
            for key in ("schema_version", "robot", "cameras"):
                if header.get(key) != manifest.get(key):
                    problems.append(f"{path}: metadata {MANIFEST_METADATA!r} {key} differs from manifest.json")
            if header.get("episode") != shard["episode"]:
                problems.append(f"{path}: metadata {MANIFEST_METADATA!r} episode is {header.get('episode')!r}, "
                                f"the manifest's shard says {shard['episode']}")
            previous_frame, previous_t = -1, -1
            stamps: dict[int, set[tuple[int, int]]] = {}
            # the reader checks each frame's episode
            for parts in source._messages({FRAME_TOPIC: "_record", JOINTS_TOPIC: "joints"}, stamps=stamps):
                frame = parts["_record"]
                if frame["frame"] <= previous_frame or frame["t_ns"] < previous_t:
                    problems.append(
                        f"{path}: episode {frame['episode']} frame {frame['frame']} (t_ns {frame['t_ns']}) out of "
                        f"order after frame {previous_frame}"
                    )
                    break
                got, expected = stamps.pop(frame["frame"]), layout.time(frame["t_ns"])
                if got != {(expected, expected)}:
                    log_time, publish_time = min(got)
                    problems.append(
                        f"{frame_where(path, frame['episode'], frame['frame'])}: log time {log_time} and publish "
                        f"time {publish_time}, expected {expected} ({layout.epoch_ns} + t_ns {frame['t_ns']}, "
                        f"schema {manifest.get('schema_version')}: docs/DATASET.md, MCAP time base)"
                    )
                    break
                previous_frame, previous_t = frame["frame"], frame["t_ns"]
            # the first frame's images, decoded and checked against the contract by the reader
            first = source.iter_frames(list(IMAGE_COLUMNS))
            next(first, None)
            first.close()
            source.check_colour_masks(layout, frames=1)
        except BodyxError as exc:
            problems.append(str(exc))
        except _DAMAGE as exc:
            problems.append(str(_damaged(path, exc)))
        return problems

    def check_colour_masks(self, layout: McapLayout, frames: int | None = None) -> None:
        """The colour-coded masks of `layout` (none: nothing to check) of the first `frames`
        frames (None: every frame) against the exact masks, each decoded and checked as a
        frame's are: `mask_colour` of the exact mask's value at every pixel, or a BodyxError
        naming the first pixel that is not."""
        if not layout.mask_colour_topics:
            return
        topics = {FRAME_TOPIC: "_record"}
        for column, topic in layout.mask_colour_topics.items():
            topics[IMAGE_TOPICS[column].topic] = column
            topics[topic.topic] = f"{column}_colour"
        frames_read = self._messages(topics)
        try:
            for n, parts in enumerate(frames_read):
                if frames is not None and n >= frames:
                    break
                where = frame_where(self.path, parts["_record"]["episode"], parts["_record"]["frame"])
                for column, topic in layout.mask_colour_topics.items():
                    _check_colour_mask(where, topic.topic, parts[f"{column}_colour"], parts[column])
        finally:
            frames_read.close()

    def _messages(self, topics: dict[str, str], encoded: frozenset[str] = frozenset(),
                  stamps: dict[int, set[tuple[int, int]]] | None = None) -> Iterator[dict[str, Any]]:
        """Per frame, the decoded message of each topic (keyed by its column name).

        Messages are grouped by `sequence` (the frame index the writer stamps on every
        message); all messages of a frame share its timestamp, so frames complete in
        order and only a couple are pending at a time. `stamps`, if given, collects each
        frame's (log time, publish time) pairs by sequence.
        """
        try:
            with open(self.path, "rb") as f:
                reader = make_reader(f, validate_crcs=True)
                _check_channels(self.path, reader, {t: MCAP_SCHEMAS[t] for t in topics}, int(self.shard["rows"]))
                pending: dict[int, dict[str, Any]] = {}
                for _schema, channel, message in reader.iter_messages(topics=list(topics)):
                    column = topics[channel.topic]
                    if stamps is not None:
                        stamps.setdefault(message.sequence, set()).add((message.log_time, message.publish_time))
                    parts = pending.setdefault(message.sequence, {})
                    if column in parts:
                        raise BodyxError(f"{self.path}: frame {message.sequence} has two {channel.topic!r} messages")
                    parts[column] = self._decode(column, message.data, message.sequence, column in encoded)
                    if len(parts) == len(topics):
                        yield pending.pop(message.sequence)
        except FileNotFoundError:
            raise BodyxError(f"{self.path}: missing (listed in the manifest's shards)") from None
        except _DAMAGE as exc:
            raise _damaged(self.path, exc) from None
        if pending:
            sequence, parts = next(iter(pending.items()))
            missing = sorted(t for t, c in topics.items() if c not in parts)
            raise BodyxError(f"{self.path}: frame {sequence} lacks {', '.join(missing)}")

    @classmethod
    def deep_check(cls, path: Path, shard: dict[str, Any], manifest: dict[str, Any], limit: int) -> list[str]:
        """Every record of the file read in order by mcap's StreamReader (magic, data
        section CRC, chunk CRCs, message indexes: what the seeking reader never reads)
        and every message of every topic decoded by its schema; then every frame through
        the reader, every image checked against the contract, and every frame's
        colour-coded masks (if the manifest's schema version has them)."""
        problems = stream_problems(path) or super().deep_check(path, shard, manifest, limit)
        if problems:
            return problems
        source = cls(path, shard, len(manifest.get("robot", {}).get("joints", [])),
                     ImageContract.from_manifest(manifest))
        try:
            source.check_colour_masks(mcap_layout(manifest.get("schema_version")))
        except BodyxError as exc:
            return [str(exc)]
        return []

    def _decode(self, column: str, data: bytes, sequence: int, encoded: bool = False) -> Any:
        where = frame_where(self.path, self.shard["episode"], sequence)
        if column == "_record":
            record = _frame_record(where, data)
            check_episode(self.path, self.shard, record["episode"], record["frame"])
            if record["frame"] != sequence:
                raise BodyxError(f"{where} topic {FRAME_TOPIC}: expected frame {sequence} (the message's "
                                 f"sequence), got frame {record['frame']}")
            return record
        if column in _COLOUR_KEYS:
            return _decode_colour_mask(where, MASK_COLOUR_TOPICS[_COLOUR_KEYS[column]].topic, data)
        if column == "joints":
            joints = JointStates.FromString(data).joints
            if len(joints) != self.n_joints:
                raise BodyxError(f"{where}: {JOINTS_TOPIC} has {len(joints)} joints, the manifest lists {self.n_joints}")
            return np.array([j.position for j in joints], dtype=np.float32)
        if IMAGE_TOPICS[column].schema == "foxglove.CompressedImage":
            image = CompressedImage.FromString(data)
            if image.format != "png":
                raise BodyxError(f"{where}: {column} is {image.format!r}, expected 'png'")
            if encoded:
                check_png(column, image.data, where, self.images.as_png())
                return image.data
            return decode_image(column, image.data, where, self.images.as_png())
        raw = _decode_raw(where, column, RawImage.FromString(data))
        check_image(column, raw, where, self.images, codec=f"{IMAGE_TOPICS[column].encoding} RawImage")
        return _png16(raw, where) if encoded else raw


FOOTER = struct.Struct("<BQQQI")   # opcode 0x02, record length 20, summary_start, summary_offset_start, summary_crc
MAGIC = b"\x89MCAP0\r\n"


def summary_crc_problems(path: Path) -> list[str]:
    """The footer's summary CRC against the bytes it covers: CRC-32 from the summary
    section's start through the footer's summary_offset_start field (the MCAP
    specification; 0 = not written). The mcap reader checks chunk CRCs but not this one,
    so a damaged summary (the index every seek goes through) would pass unnoticed."""
    data = path.read_bytes()
    start = len(data) - len(MAGIC) - FOOTER.size
    if start < len(MAGIC) or data[-len(MAGIC):] != MAGIC:
        return [f"{path}: damaged or cut-short MCAP file (no footer and closing magic)"]
    opcode, length, summary_start, _, crc = FOOTER.unpack_from(data, start)
    if opcode != 0x02 or length != FOOTER.size - 9 or not (summary_start == 0 or len(MAGIC) <= summary_start <= start):
        return [f"{path}: damaged MCAP footer (opcode {opcode:#x}, length {length}, summary at {summary_start})"]
    if crc != 0 and zlib.crc32(data[summary_start or start:start + FOOTER.size - 4]) != crc:
        return [f"{path}: the summary section fails its CRC (damaged index, statistics or attachments index)"]
    return []


def read_shard_manifest(path: Path) -> dict[str, Any]:
    """The manifest header a shard was written with (its `bodyx.manifest` metadata record)."""
    try:
        with open(path, "rb") as f:
            for record in make_reader(f, validate_crcs=True).iter_metadata():
                if record.name == MANIFEST_METADATA:
                    return json.loads(record.metadata["manifest.json"])
    except _DAMAGE as exc:
        raise _damaged(path, exc) from None
    raise BodyxError(f"{path}: no {MANIFEST_METADATA!r} metadata record (not a bodyx MCAP shard?)")


def _check_channels(path: Path, reader: McapReader, schemas: dict[str, str], rows: int) -> None:
    """Every topic exists with its schema and exactly one message per manifest row."""
    summary = reader.get_summary()
    if summary is None or summary.statistics is None:
        raise BodyxError(f"{path}: MCAP file has no summary statistics (cut short or not written by bodyx)")
    by_topic = {channel.topic: channel for channel in summary.channels.values()}
    for topic, schema_name in schemas.items():
        channel = by_topic.get(topic)
        if channel is None:
            raise BodyxError(f"{path}: no {topic!r} channel (docs/DATASET.md)")
        schema = summary.schemas.get(channel.schema_id)
        if schema is None or schema.name != schema_name:
            found = schema.name if schema else "no schema"
            raise BodyxError(f"{path}: channel {topic!r} has schema {found!r}, expected {schema_name!r}")
        count = summary.statistics.channel_message_counts.get(channel.id, 0)
        if count != rows:
            raise BodyxError(f"{path}: channel {topic!r} has {count} messages, the manifest says {rows} rows")


# How `deep_check` decodes each schema's messages: protobuf classes, and the JSON record.
_PROTOBUF = {"foxglove.CompressedImage": CompressedImage, "foxglove.RawImage": RawImage,
             "foxglove.CameraCalibration": CameraCalibration, "foxglove.FrameTransforms": FrameTransforms,
             "foxglove.JointStates": JointStates}


def stream_problems(path: Path) -> list[str]:
    """Read every record of an MCAP file in order, CRCs validated (mcap's StreamReader,
    magic not skipped, so the data section CRC is checked too), and decode every message
    by its channel's schema. One line at the first problem: after a torn record nothing
    later can be located. A record can be no longer than the file, so a damaged record
    length fails at once instead of asking for gigabytes."""
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    messages = 0
    try:
        with open(path, "rb") as f:
            reader = StreamReader(f, skip_magic=False, validate_crcs=True,
                                  record_size_limit=max(path.stat().st_size, 1))
            for record in reader.records:
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    if record.schema_id not in schemas:
                        return [f"{path}: channel {record.topic!r} names schema {record.schema_id}, which no "
                                f"schema record before it defines"]
                    channels[record.id] = (record.topic, schemas[record.schema_id])
                elif isinstance(record, Message):
                    if record.channel_id not in channels:
                        return [f"{path}: message {messages} is on channel {record.channel_id}, "
                                f"which no channel record before it defines"]
                    topic, schema = channels[record.channel_id]
                    where = f"{path}: message {messages} (topic {topic}, sequence {record.sequence})"
                    if schema in _PROTOBUF:
                        _PROTOBUF[schema].FromString(record.data)
                    else:
                        _frame_record(where, record.data)
                    messages += 1
    except BodyxError as exc:
        return [str(exc)]
    except (*_DAMAGE, ValueError) as exc:   # CRCValidationError and mcap's record errors are ValueErrors
        return [f"{path}: damaged MCAP record after {messages} messages "
                f"({type(exc).__name__}: {first_line(exc)}; mcap's StreamReader)"]
    return []


def _frame_record(where: str, data: bytes) -> dict[str, Any]:
    """A `/bodyx/frame` JSON record, its fields' types and lengths checked against the
    contract (FRAME_RECORD_SCHEMA), so that no later lookup can fail on it."""
    try:
        record = json.loads(data)
    except (ValueError, UnicodeDecodeError):
        raise BodyxError(f"{where} topic {FRAME_TOPIC}: expected a JSON object, got {len(data)} bytes "
                         f"that are not JSON") from None
    if not isinstance(record, dict):
        raise BodyxError(f"{where} topic {FRAME_TOPIC}: expected a JSON object, got {type(record).__name__}")
    for name in RECORD_COLUMNS:
        value, spec = record.get(name), contract_column(name)
        if spec.kind == "int":
            ok = isinstance(value, int) and not isinstance(value, bool)
            expected = "an integer"
        else:
            ok = isinstance(value, list) and len(value) == spec.length and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
            expected = f"{spec.length} numbers"
        if not ok:
            raise BodyxError(f"{where} topic {FRAME_TOPIC} field {name}: expected {expected}, "
                             f"got {json.dumps(value)[:60]}")
    return record


def _decode_colour_mask(where: str, topic: str, data: bytes) -> np.ndarray:
    """A colour-coded mask's message -> HxWx3 uint8 RGB (shape and values are checked
    against its exact mask by `_check_colour_mask`)."""
    image = CompressedImage.FromString(data)
    if image.format != "png" or image.data[:len(PNG_SIGNATURE)] != PNG_SIGNATURE:
        raise BodyxError(f"{where} topic {topic}: expected an 8-bit RGB PNG, got format {image.format!r} "
                         f"starting {image.data[:8].hex()}")
    pixels = cv2.imdecode(np.frombuffer(image.data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if pixels is None or pixels.dtype != np.uint8 or pixels.ndim != 3 or pixels.shape[2] != 3:
        got = "a PNG that does not decode" if pixels is None else f"a PNG of {pixels.dtype} with shape {pixels.shape}"
        raise BodyxError(f"{where} topic {topic}: expected an 8-bit RGB PNG, got {got}")
    return cv2.cvtColor(pixels, cv2.COLOR_BGR2RGB)


def _check_colour_mask(where: str, topic: str, rgb: np.ndarray, mask: np.ndarray) -> None:
    """`rgb` is `mask_colour` of `mask` at every pixel."""
    if rgb.shape[:2] != mask.shape:
        raise BodyxError(f"{where} topic {topic}: expected {mask.shape[1]}x{mask.shape[0]} px like its exact "
                         f"mask, got {rgb.shape[1]}x{rgb.shape[0]}")
    lut = np.array([mask_colour(label) for label in range(int(mask.max(initial=0)) + 1)], dtype=np.uint8)
    wrong = np.any(rgb != lut[mask], axis=2)
    if wrong.any():
        y, x = (int(v) for v in np.argwhere(wrong)[0])
        raise BodyxError(f"{where} topic {topic}: {int(wrong.sum())} px are not the colour of the exact mask's "
                         f"part (bodyx.contract.mask_colour), the first at x={x} y={y}: "
                         f"{tuple(int(v) for v in rgb[y, x])} for mask value {int(mask[y, x])}, expected "
                         f"{mask_colour(int(mask[y, x]))}")


def _record_value(name: str, record: dict[str, Any]) -> Any:
    if name == "base_pose":
        return np.asarray(record[name], dtype=np.float32)
    if name == "T_world_left":
        return np.asarray(record[name], dtype=np.float64)
    return int(record[name])


def _decode_raw(where: str, column: str, image: RawImage) -> np.ndarray:
    if image.encoding not in ("16UC1", "mono16") or image.step != 2 * image.width:
        raise BodyxError(f"{where}: {column} is {image.encoding!r} with step {image.step}, expected 16-bit single channel")
    if len(image.data) != image.step * image.height:
        raise BodyxError(f"{where}: {column} has {len(image.data)} bytes, expected {image.step * image.height}")
    return np.frombuffer(image.data, dtype="<u2").reshape(image.height, image.width).astype(np.uint16)


def _png16(image: np.ndarray, where: str) -> bytes:
    """A raw 16-bit image as the lossless PNG that Parquet shards store."""
    ok, png = cv2.imencode(".png", image)
    if not ok:
        raise BodyxError(f"{where}: cv2.imencode failed on a 16-bit image")
    return png.tobytes()


def _damaged(path: Path, exc: BaseException) -> BodyxError:
    detail = str(exc).strip().splitlines()[0] if str(exc).strip() else "unexpected end of file"
    return BodyxError(f"{path}: damaged or cut-short MCAP file ({type(exc).__name__}: {detail})")
