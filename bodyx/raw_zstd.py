"""The `raw-zstd` image codec (bodyx.contract.IMAGE_CODECS): an image's NPY file in one zstd frame.

Shared by the generator (encoding) and the readers (decoding, under their contract
checks), so both halves agree on the bytes without the evaluator importing the generator.
NPY rather than bare pixels so that a cell describes itself: numpy's header names the
dtype (little-endian) and the shape, and `numpy.load(io.BytesIO(zstd_decompress(cell)))`
decodes it anywhere. The frame carries its content size (a reader can refuse a wrong
size before it decompresses) and an XXH64 checksum (a damaged cell fails to decode
instead of giving other pixels, as a PNG's chunk CRCs do). Level 1: on noisy rendered
RGB, higher levels cost twice the time for 1 % fewer bytes.
"""
from __future__ import annotations

import ast
import io
from functools import lru_cache

import numpy as np
import zstandard

LEVEL = 1
NPY_MAGIC = b"\x93NUMPY"
_PEEK_BYTES = 4096   # enough decompressed bytes for any NPY header this codec writes

_COMPRESSOR = zstandard.ZstdCompressor(level=LEVEL, write_checksum=True, write_content_size=True)
_DECOMPRESSOR = zstandard.ZstdDecompressor()


class RawZstdError(ValueError):
    """A cell that is not a valid raw-zstd image; the message says what it is instead."""


@lru_cache(maxsize=64)
def npy_header(shape: tuple[int, ...], dtype: str) -> bytes:
    """The NPY (version 1.0) header numpy writes for a C-ordered array of `shape` and `dtype`."""
    buf = io.BytesIO()
    descr = np.lib.format.dtype_to_descr(np.dtype(dtype).newbyteorder("<"))
    np.lib.format.write_array_header_1_0(buf, {"descr": descr, "fortran_order": False, "shape": shape})
    return buf.getvalue()


def encode(image: np.ndarray) -> bytes:
    """The raw-zstd cell of `image` (stored little-endian, C order)."""
    pixels = np.ascontiguousarray(image, dtype=image.dtype.newbyteorder("<"))
    return _COMPRESSOR.compress(npy_header(pixels.shape, pixels.dtype.str) + pixels.tobytes())


def content_size(data: bytes) -> int:
    """The decompressed size the frame header declares (-1: not declared)."""
    try:
        return zstandard.frame_content_size(data)
    except zstandard.ZstdError as exc:
        raise RawZstdError(f"a zstd frame with an unreadable header ({exc})") from None


def decompress(data: bytes, size: int) -> bytes:
    """The frame's content, at most `size` bytes; RawZstdError if damaged (checksum, cut short)."""
    try:
        out = _DECOMPRESSOR.decompress(data, max_output_size=size)
    except zstandard.ZstdError as exc:
        raise RawZstdError(f"a zstd frame that does not decode ({str(exc).strip().splitlines()[0]})") from None
    if len(out) != size:
        raise RawZstdError(f"a zstd frame of {len(out)} bytes where its header declares {size}")
    return out


@lru_cache(maxsize=64)
def parse_header(head: bytes) -> tuple[tuple[int, ...], np.dtype, int]:
    """(shape, dtype, header length) from the first bytes of an NPY file; RawZstdError if
    they are no NPY 1.0 header of a C-ordered numeric array."""
    if not head.startswith(NPY_MAGIC + b"\x01\x00") or len(head) < 10:
        raise RawZstdError("a zstd frame that does not hold an NPY file")
    length = 10 + int.from_bytes(head[8:10], "little")
    try:
        header = ast.literal_eval(head[10:length].decode("latin-1"))
        dtype = np.dtype(header["descr"])
        shape = tuple(int(n) for n in header["shape"])
        if header["fortran_order"] or dtype.kind not in "uif" or len(head) < length:
            raise ValueError
    except (ValueError, SyntaxError, KeyError, TypeError):
        raise RawZstdError("a zstd frame whose NPY header is not a C-ordered numeric array") from None
    return shape, dtype, length


def peek(data: bytes) -> tuple[tuple[int, ...], np.dtype]:
    """The shape and dtype a cell's header declares, decompressing only its first bytes
    (a cell declaring a huge image is described without allocating it)."""
    try:
        with _DECOMPRESSOR.stream_reader(data) as reader:
            head = reader.read(_PEEK_BYTES)
    except zstandard.ZstdError as exc:
        raise RawZstdError(f"a zstd frame that does not decode ({str(exc).strip().splitlines()[0]})") from None
    shape, dtype, length = parse_header(bytes(head[:min(len(head), 10 + int.from_bytes(head[8:10], "little"))]))
    return shape, dtype


def decode(data: bytes, max_bytes: int = 1 << 31) -> np.ndarray:
    """A raw-zstd cell -> its array (read-only, native byte order for the dtypes bodyx writes)."""
    size = content_size(data)
    if size < 0 or size > max_bytes:
        raise RawZstdError(f"a zstd frame declaring {size} bytes (expected a size up to {max_bytes})")
    buf = decompress(data, size)
    shape, dtype, length = parse_header(buf[:10 + int.from_bytes(buf[8:10], "little")] if len(buf) >= 10 else buf)
    if size != length + int(np.prod(shape)) * dtype.itemsize:
        raise RawZstdError(f"an NPY file of {size} bytes that does not hold its {shape} {dtype.name} array")
    return np.frombuffer(buf, dtype, offset=length).reshape(shape)
