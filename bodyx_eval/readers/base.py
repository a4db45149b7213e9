"""What every shard reader shares: the `FrameSource` interface, and the decoding of the
contract's image columns with every decoded image checked against the contract
(docs/DATASET.md, `bodyx.contract`) as it is decoded.

The check is part of the decode because a consumer (`ablate`, `dense`, `view`) cannot be
trusted to look: a 95x72 image in a 96x72 dataset, a JPEG, an 8-bit depth or a mask value
no part has would otherwise be scored silently. It costs what the decode already does
plus a few comparisons: the PNG signature before decoding, the decoded array's shape and
dtype, and for masks one `max()` (and a `bincount` only when the labels are not 0..n).
The codec is the manifest's (`image_codec`, PNG when absent): a `raw-zstd` cell is checked
by its zstd magic, its declared content size and its NPY header against the same contract.
"""
from __future__ import annotations

import dataclasses
import struct
import zlib
from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import cv2
import numpy as np

from bodyx import raw_zstd
from bodyx.contract import (COLUMN_NAMES, IMAGE_CODECS, MANIFEST_IMAGE_CODEC, MASK_COLUMNS, PNG_CODEC, PNG_SIGNATURE,
                            ZSTD_MAGIC, column, manifest_image_codec, mask_labels)
from bodyx_eval.errors import BodyxError

# Signatures of the formats OpenCV would also decode, to say what a wrong cell holds.
_OTHER_CODECS = ((b"\xff\xd8\xff", "JPEG"), (b"GIF8", "GIF"), (b"BM", "BMP"), (b"II*\x00", "TIFF"),
                 (b"MM\x00*", "TIFF"), (b"RIFF", "RIFF/WebP"), (b"\x00\x00\x00\x0cjP", "JPEG 2000"),
                 (b"qoif", "QOI"), (b"\xff\x0a", "JPEG XL"), (PNG_SIGNATURE, "PNG"), (ZSTD_MAGIC, "zstd"))
# A PNG's IHDR chunk right after the signature: length 13, b"IHDR", width, height, bit depth, colour type.
_IHDR = struct.Struct(">I4sIIBB")
_CHUNK = struct.Struct(">I4s")   # every chunk: data length, type; then the data and a CRC-32 of type + data
_CRC = struct.Struct(">I")
# PNG colour type -> channels as OpenCV's IMREAD_UNCHANGED gives them (palette -> BGR).
_PNG_CHANNELS = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}


@dataclass(frozen=True)
class ImageContract:
    """What a dataset's manifest says every image must be beyond its column's type: the
    cameras' `width` x `height`, and the mask values allowed (0 and the robot.parts keys).
    None = not known (a reader built without a manifest checks codec, dtype and channels only).
    `codec`: how the cells are encoded (bodyx.contract.IMAGE_CODECS)."""

    width: int | None = None
    height: int | None = None
    labels: tuple[int, ...] | None = None
    codec: str = PNG_CODEC

    @classmethod
    def from_manifest(cls, manifest: dict[str, Any]) -> "ImageContract":
        """The manifest's cameras, parts and image codec; an unknown codec is one line."""
        cameras = manifest.get("cameras") or {}
        parts = (manifest.get("robot") or {}).get("parts")
        codec = manifest_image_codec(manifest)
        if codec not in IMAGE_CODECS:
            raise BodyxError(f"manifest.json: {MANIFEST_IMAGE_CODEC}: expected one of {', '.join(IMAGE_CODECS)}, "
                             f"got {codec!r}")
        return cls(cameras.get("width"), cameras.get("height"), None if parts is None else mask_labels(parts), codec)

    def as_png(self) -> "ImageContract":
        """This contract for cells that are PNG whatever the dataset's codec (MCAP's colour images)."""
        return self if self.codec == PNG_CODEC else dataclasses.replace(self, codec=PNG_CODEC)

    @property
    def codec_label(self) -> str:
        """The codec as an error line names it."""
        return "PNG" if self.codec == PNG_CODEC else self.codec

    def expected(self, name: str, codec: str | None = None) -> str:
        """The contract for column `name`, as the error line says it: `a 96x72 PNG of uint16 (1 channel)`."""
        codec = self.codec_label if codec is None else codec
        spec = column(name)
        size = f"{self.width}x{self.height} " if self.width is not None and self.height is not None else ""
        plural = "s" if spec.channels != 1 else ""
        return f"a {size}{codec} of {spec.image_dtype} ({spec.channels} channel{plural})"

    @property
    def _contiguous(self) -> bool:
        return self.labels is not None and self.labels == tuple(range(len(self.labels)))


def _describe(shape: tuple[int, ...], dtype: np.dtype | str, codec: str = "PNG") -> str:
    channels = 1 if len(shape) == 2 else shape[2]
    plural = "s" if channels != 1 else ""
    return f"a {shape[1]}x{shape[0]} {codec} of {np.dtype(dtype).name} ({channels} channel{plural})"


def _not_png(data: bytes, signature: bytes = PNG_SIGNATURE) -> str | None:
    """What `data` is if it does not start with `signature` (the PNG one unless told)."""
    if not data:
        return "an empty cell"
    if not isinstance(data, bytes):
        return f"a {type(data).__name__}, not bytes"
    if data[:len(signature)] == signature:
        return None
    for signature, codec in _OTHER_CODECS:
        if data.startswith(signature):
            return f"{codec} bytes"
    return f"{len(data)} bytes that are not an image (starting {data[:8].hex()})"


def _fail(name: str, where: str, contract: ImageContract, got: str, codec: str | None = None) -> BodyxError:
    prefix = f"{where} column {name}" if where else f"column {name}"
    return BodyxError(f"{prefix}: expected {contract.expected(name, codec)}, got {got}")


def _broken_chunk(data: bytes) -> str | None:
    """What is wrong with a PNG's chunks (None: every chunk complete and passing its CRC,
    through IEND). libpng prints its own line to stderr before OpenCV gives up on a cut
    or damaged PNG; walking the chunks first refuses those in our one line instead. A
    loop over a few dozen chunks and a C CRC-32 (~3 GB/s): about 1 % of a decode."""
    view, offset, end = memoryview(data), len(PNG_SIGNATURE), len(data)
    while True:
        if offset + _CHUNK.size + _CRC.size > end:
            return f"a PNG cut short ({end} bytes, no IEND chunk)"
        length, kind = _CHUNK.unpack_from(data, offset)
        stop = offset + _CHUNK.size + length
        if stop + _CRC.size > end:
            return f"a PNG cut short ({end} bytes, a {kind.decode('latin-1')!r} chunk of {length})"
        if zlib.crc32(view[offset + 4:stop]) != _CRC.unpack_from(data, stop)[0]:
            return f"a PNG whose {kind.decode('latin-1')!r} chunk fails its CRC"
        if kind == b"IEND":
            return None
        offset = stop + _CRC.size


def check_png(name: str, data: bytes, where: str = "", contract: ImageContract = ImageContract()) -> None:
    """A PNG's bytes against the contract without decoding them: the signature, every
    chunk complete with its CRC, and the IHDR chunk's size, bit depth and channels. The
    whole check for an image passed on as bytes (`encoded`), and run by `decode_image`
    before it decodes, so a header claiming 100000x100000 is refused before OpenCV
    allocates it. Mask values cannot be seen without decoding: `decode_image` checks them."""
    contract = contract.as_png()
    other = _not_png(data)
    if other is not None:
        raise _fail(name, where, contract, other)
    broken = _broken_chunk(data)
    if broken is not None:
        raise _fail(name, where, contract, broken)
    try:
        length, kind, width, height, depth, colour = _IHDR.unpack_from(data, len(PNG_SIGNATURE))
    except struct.error:
        raise _fail(name, where, contract, f"a PNG cut short ({len(data)} bytes)") from None
    if length != 13 or kind != b"IHDR" or colour not in _PNG_CHANNELS:
        raise _fail(name, where, contract, "a PNG without a valid IHDR chunk")
    shape = (height, width) + (() if _PNG_CHANNELS[colour] == 1 else (_PNG_CHANNELS[colour],))
    _check_array(name, shape, np.dtype(np.uint16 if depth == 16 else np.uint8), where, contract)


def _check_array(name: str, shape: tuple[int, ...], dtype: np.dtype, where: str, contract: ImageContract,
                 codec: str | None = None) -> None:
    codec = contract.codec_label if codec is None else codec
    spec = column(name)
    channels = 1 if len(shape) == 2 else shape[2]
    size_ok = (contract.height is None or shape[0] == contract.height) and (
        contract.width is None or shape[1] == contract.width)
    if not size_ok or channels != spec.channels or dtype != np.dtype(spec.image_dtype):
        raise _fail(name, where, contract, _describe(shape, dtype, codec), codec)


def check_image(name: str, image: np.ndarray, where: str = "", contract: ImageContract = ImageContract(),
                codec: str | None = None) -> None:
    """A decoded image of column `name` against the contract: size, dtype, channels and,
    for a mask, that every value is 0 or a robot.parts key. One max() per mask; the
    bincount that names the wrong values runs only when the labels are not 0..n or on failure."""
    _check_array(name, image.shape, image.dtype, where, contract, codec)
    if name not in MASK_COLUMNS or contract.labels is None or image.size == 0:
        return
    top = int(image.max())
    if contract._contiguous and top <= contract.labels[-1]:
        return
    counts = np.bincount(image.ravel(), minlength=top + 1)
    bad = [int(v) for v in np.flatnonzero(counts) if int(v) not in contract.labels]
    if bad:
        listed = ", ".join(f"{v} ({counts[v]} px)" for v in bad[:5]) + (", ..." if len(bad) > 5 else "")
        prefix = f"{where} column {name}" if where else f"column {name}"
        raise BodyxError(f"{prefix}: expected mask values {', '.join(map(str, contract.labels))} "
                         f"(0 = world, the rest robot.parts keys), got {listed}")


def decode_raw_zstd(name: str, data: bytes, where: str = "", contract: ImageContract = ImageContract()) -> np.ndarray:
    """A raw-zstd cell (bodyx.raw_zstd) -> array, checked against the contract like a PNG:
    the zstd magic, then the content size its frame declares against the manifest's size,
    dtype and channels, before anything is decompressed (a cell declaring a huge image is
    refused without allocating it), then the frame's checksum (as it decodes) and its NPY
    header. The mismatch path peeks at the header to say what the cell holds instead."""
    other = _not_png(data, ZSTD_MAGIC)
    if other is not None:
        raise _fail(name, where, contract, other)
    spec = column(name)
    try:
        size = raw_zstd.content_size(data)
        if contract.width is not None and contract.height is not None:
            shape = (contract.height, contract.width) + (() if spec.channels == 1 else (spec.channels,))
            header = raw_zstd.npy_header(shape, np.dtype(spec.image_dtype).str)
            if size == len(header) + int(np.prod(shape)) * np.dtype(spec.image_dtype).itemsize:
                buf = raw_zstd.decompress(data, size)
                if buf.startswith(header):
                    image = np.frombuffer(buf, spec.image_dtype, offset=len(header)).reshape(shape)
                    check_image(name, image, where, contract)
                    return image
        got_shape, got_dtype = raw_zstd.peek(data)
        _check_array(name, got_shape, got_dtype, where, contract)
        image = raw_zstd.decode(data, max_bytes=max(size, 0))
    except raw_zstd.RawZstdError as exc:
        raise _fail(name, where, contract, str(exc)) from None
    check_image(name, image, where, contract)
    return image


def to_png(image: np.ndarray) -> bytes:
    """A decoded contract image (RGB or 16-bit grey) as PNG bytes, for a consumer that asked
    for `encoded` images of a dataset stored otherwise (lossless: it decodes to `image`)."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 else image)
    if not ok:
        raise BodyxError("cv2.imencode failed on a decoded image")
    return buf.tobytes()


def encoded_image(name: str, data: bytes, where: str = "", contract: ImageContract = ImageContract()) -> bytes:
    """A cell as PNG bytes (what `encoded` asks for): a PNG checked up to its header and
    passed on, any other codec decoded, checked and PNG-encoded."""
    if contract.codec == PNG_CODEC:
        check_png(name, data, where, contract)
        return data
    return to_png(decode_image(name, data, where, contract))


def decode_image(name: str, data: bytes, where: str = "", contract: ImageContract = ImageContract()) -> np.ndarray:
    """The bytes of an image column -> array: RGB HxWx3 uint8, or HxW uint16 (depth mm,
    masks), checked against the contract (`check_image`) before it is returned. The
    contract's codec says how the cell is encoded: PNG here, raw-zstd in `decode_raw_zstd`.

    The PNG itself is checked first (`check_png`: OpenCV decodes JPEG, BMP, ... just as readily);
    IMREAD_UNCHANGED keeps an 8-bit or 3-channel depth what it is, so it fails the dtype
    check instead of being converted. cv2 decodes colour as BGR; the contract's images
    are RGB, so they are swapped here, once, for every frame source.
    """
    contract = contract if contract is not None else ImageContract()
    if contract.codec != PNG_CODEC:
        return decode_raw_zstd(name, data, where, contract)
    check_png(name, data, where, contract)
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise _fail(name, where, contract, f"a PNG that does not decode ({len(data)} bytes)")
    check_image(name, image, where, contract)
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    return image


def frame_where(path: Path, episode: Any, frame: Any) -> str:
    """How an error line names a row: `<shard path>: episode E frame F`."""
    return f"{path}: episode {episode} frame {frame}"


def check_episode(path: Path, shard: dict[str, Any], episode: int, frame: Any) -> None:
    """A row's own episode against the manifest's shard entry: a shard copied over another
    episode's (and resealed with its sha256) carries the wrong episode in every row."""
    if episode != int(shard["episode"]):
        raise BodyxError(f"{frame_where(path, episode, frame)} column episode: expected {shard['episode']} "
                         f"(the manifest's episode for this shard), got {episode}")


def first_line(exc: BaseException) -> str:
    """A library error as one line (pyarrow's and mcap's messages run over several)."""
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]


class FrameSource(ABC):
    """Reads the frames of one shard file, in frame order, decoding only what is asked.

    One instance per shard. `iter_frames` yields dicts with the requested columns plus
    `episode` and `frame` (cheap, and every consumer needs to know where a frame is from).
    Every row's episode is checked against the shard's manifest entry and every decoded
    image against `images` (the manifest's cameras and parts) as it is read: a reader
    never hands a consumer a frame the contract does not allow.
    Image columns named in `encoded` come back as PNG bytes instead of arrays: a consumer
    that only passes images on (the rerun viewer) then skips a decode and a re-encode;
    those are checked up to what a PNG header says (codec, size, dtype, channels).
    `check` is the format's part of `bodyx-eval verify`: it lists problems instead of
    stopping at the first; `deep_check` reads and decodes everything.
    """

    format: ClassVar[str]

    def __init__(self, path: Path, shard: dict[str, Any], n_joints: int,
                 images: ImageContract | None = None) -> None:
        self.path = path
        self.shard = shard
        self.n_joints = n_joints
        self.images = images if images is not None else ImageContract()

    @abstractmethod
    def iter_frames(self, columns: Sequence[str], encoded: frozenset[str] = frozenset()) -> Iterator[dict[str, Any]]:
        """Decoded frames of this shard in frame order (`encoded` image columns as PNG bytes)."""

    @abstractmethod
    def joints(self) -> np.ndarray:
        """(rows, n_joints) float64: the joints column alone."""

    @classmethod
    def check(cls, path: Path, shard: dict[str, Any], manifest: dict[str, Any]) -> list[str]:
        """Problems with this shard's content against the contract (for `bodyx-eval verify`)."""
        return []

    @classmethod
    def deep_check(cls, path: Path, shard: dict[str, Any], manifest: dict[str, Any], limit: int) -> list[str]:
        """Problems found by reading every column of every row (`verify --deep`), at most
        `limit`. This default reads every frame through `iter_frames` and stops at the
        first problem; a format that can go on past a bad cell overrides it."""
        source = cls(path, shard, len(manifest.get("robot", {}).get("joints", [])),
                     ImageContract.from_manifest(manifest))
        try:
            for _ in source.iter_frames(list(COLUMN_NAMES)):
                pass
        except BodyxError as exc:
            return [str(exc)]
        return []
