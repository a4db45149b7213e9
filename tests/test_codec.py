"""The image codecs of Parquet shards (`bodyx-generate --image-codec`, docs/DATASET.md, Image codecs).

Every codec must give back the exact pixels (real encoders and decoders, over arbitrary
array contents), a dataset generated with each must read back to the PNG dataset's
arrays for the same seed and pass `verify --deep`, a PNG dataset must keep today's
schema version and manifest keys (its bytes), and a damaged raw-zstd cell must be one
line naming the shard, the frame and the column, as a damaged PNG is.
"""
from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import zstandard
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from bodyx import raw_zstd
from bodyx.contract import COLUMN_NAMES, IMAGE_CODECS, IMAGE_COLUMNS, dataset_schema_version
from bodyx.files import sha256_file
from bodyx_eval.dataset import Dataset
from bodyx_eval.errors import BodyxError
from bodyx_eval.readers.base import ImageContract, decode_image
from bodyx_eval.verify import verify_dataset
from conftest import ROOT, edit_manifest, run_generate
from generate.encode import ENCODERS

SMALL = ("--preset", "tiny", "--seed", "3", "--episodes", "2", "--frames-per-episode", "8")
EXPECT_16 = "expected a 96x72 raw-zstd of uint16 (1 channel)"


def _contract(codec: str, image: np.ndarray) -> ImageContract:
    return ImageContract(width=image.shape[1], height=image.shape[0], codec=codec)


# Contents: any pixel values, including every mask label and the full 16-bit range.
RGB = arrays(np.uint8, st.tuples(st.integers(1, 40), st.integers(1, 40), st.just(3)))
GREY16 = arrays(np.uint16, st.tuples(st.integers(1, 40), st.integers(1, 40)))


@pytest.mark.parametrize("codec", IMAGE_CODECS)
@settings(max_examples=40, deadline=None)
@given(rgb=RGB, grey=GREY16)
def test_each_codec_round_trips_the_exact_pixels(codec, rgb, grey):
    for name, image in (("left_rgb", rgb), ("left_depth", grey), ("left_mask", grey)):
        back = decode_image(name, ENCODERS[codec](image), "", _contract(codec, image))
        assert back.dtype == image.dtype and np.array_equal(back, image), (codec, name)


@pytest.fixture(scope="module")
def datasets(tmp_path_factory) -> dict[str, Path]:
    """The same tiny config and seed, once per codec."""
    root = tmp_path_factory.mktemp("codecs")
    out = {}
    for codec in IMAGE_CODECS:
        out[codec] = root / codec
        run_generate(*SMALL, "--image-codec", codec, "--out", str(out[codec]))
    return out


def _frames(path: Path) -> list[dict]:
    return list(Dataset.open(path).iter_frames(list(COLUMN_NAMES)))


def test_every_codec_reads_back_to_the_png_datasets_arrays(datasets):
    png = _frames(datasets["png"])
    assert len(png) == 16
    for codec in IMAGE_CODECS:
        frames = _frames(datasets[codec])
        assert len(frames) == len(png)
        for a, b in zip(png, frames):
            for name in COLUMN_NAMES:
                assert np.array_equal(np.asarray(a[name]), np.asarray(b[name])), (codec, name, a["frame"])
                assert np.asarray(a[name]).dtype == np.asarray(b[name]).dtype


@pytest.mark.parametrize("codec", IMAGE_CODECS)
def test_every_codec_passes_verify_deep(datasets, codec):
    assert verify_dataset(datasets[codec], deep=True) == []
    done = subprocess.run([sys.executable, "-m", "bodyx_eval.cli", "verify", "--deep", str(datasets[codec])],
                          capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert done.returncode == 0, done.stderr


def test_the_manifest_and_the_shards_record_the_codec(datasets):
    for codec in IMAGE_CODECS:
        manifest = json.loads((datasets[codec] / "manifest.json").read_text())
        version = dataset_schema_version(codec)
        assert manifest["schema_version"] == version
        shard = datasets[codec] / manifest["shards"][0]["path"]
        assert pq.read_schema(shard).metadata[b"bodyx.schema_version"] == version.encode()
        if codec == "png":   # a PNG dataset is what it was before codecs: no new key, schema 1.1
            assert "image_codec" not in manifest and "image_codec" not in manifest["config"]
            assert version == "1.1"
        else:
            assert manifest["image_codec"] == manifest["config"]["image_codec"] == codec
            assert version == "1.2"


def test_a_raw_zstd_cell_decodes_with_zstd_and_numpy_alone(datasets):
    """What docs/DATASET.md tells a foreign reader to do gives the reader's arrays."""
    shard = datasets["raw-zstd"] / "frames" / "episode-000001.parquet"
    table = pq.read_table(shard)
    frames = list(Dataset.open(datasets["raw-zstd"]).iter_frames(list(IMAGE_COLUMNS)))[8:]
    for row, frame in enumerate(frames):
        for name in IMAGE_COLUMNS:
            cell = table.column(name)[row].as_py()
            foreign = np.load(io.BytesIO(zstandard.ZstdDecompressor().decompress(cell)))
            assert np.array_equal(foreign, frame[name])


def test_encoded_images_of_a_raw_zstd_dataset_are_the_same_pngs_pixels(datasets):
    import cv2

    frames = Dataset.open(datasets["raw-zstd"]).iter_frames(["left_rgb", "left_mask"], encoded=["left_rgb", "left_mask"])
    arrays_ = Dataset.open(datasets["png"]).iter_frames(["left_rgb", "left_mask"])
    for enc, dec in zip(frames, arrays_):
        assert enc["left_rgb"][:8] == b"\x89PNG\r\n\x1a\n"
        rgb = cv2.cvtColor(cv2.imdecode(np.frombuffer(enc["left_rgb"], np.uint8), cv2.IMREAD_UNCHANGED),
                           cv2.COLOR_BGR2RGB)
        assert np.array_equal(rgb, dec["left_rgb"])
        assert np.array_equal(cv2.imdecode(np.frombuffer(enc["left_mask"], np.uint8), cv2.IMREAD_UNCHANGED),
                              dec["left_mask"])


# ------------------------------------------------------------------ damaged cells
ROW = 5


def _damage(root: Path, column: str, make) -> tuple[Path, int]:
    """Replace episode 1's row ROW cell of `column` by `make(decoded original, cell)`,
    rewrite the shard with page checksums and reseal the manifest (sha256, bytes)."""
    shard = root / "frames" / "episode-000001.parquet"
    table = pq.read_table(shard)
    values = table.column(column).to_pylist()
    values[ROW] = make(raw_zstd.decode(values[ROW]), values[ROW])
    i = table.schema.get_field_index(column)
    pq.write_table(table.set_column(i, table.schema.field(i), pa.array(values, pa.binary())), shard,
                   write_page_checksum=True)
    edit_manifest(root, lambda m: next(s for s in m["shards"] if s["path"].endswith(shard.name)).update(
        sha256=sha256_file(shard), bytes=shard.stat().st_size))
    return shard, int(table.column("frame")[ROW].as_py())


def _flipped(cell: bytes) -> bytes:
    data = bytearray(cell)
    data[len(data) // 2] ^= 0xFF
    return bytes(data)


DAMAGES = {
    "wrong_size": ("left_depth", lambda im, cell: raw_zstd.encode(im[:, :95]),
                   f"{EXPECT_16}, got a 95x72 raw-zstd of uint16 (1 channel)"),
    "wrong_dtype": ("left_mask", lambda im, cell: raw_zstd.encode(im.astype(np.uint8)),
                    f"{EXPECT_16}, got a 96x72 raw-zstd of uint8 (1 channel)"),
    "rgb_as_grey": ("left_rgb", lambda im, cell: raw_zstd.encode(im[:, :, 0]),
                    "expected a 96x72 raw-zstd of uint8 (3 channels), got a 96x72 raw-zstd of uint8 (1 channel)"),
    "a_png": ("left_depth", lambda im, cell: ENCODERS["png"](im), f"{EXPECT_16}, got PNG bytes"),
    "cut": ("left_depth", lambda im, cell: cell[: len(cell) // 2],
            f"{EXPECT_16}, got a zstd frame that does not decode ("),
    "flipped_byte": ("left_mask", lambda im, cell: _flipped(cell),
                     f"{EXPECT_16}, got a zstd frame that does not decode ("),
    "not_npy": ("left_mask", lambda im, cell: zstandard.ZstdCompressor().compress(im.tobytes()),
                f"{EXPECT_16}, got a zstd frame that does not hold an NPY file"),
    "huge": ("left_depth", lambda im, cell: raw_zstd.encode(np.zeros((5000, 5000), np.uint16)),
             f"{EXPECT_16}, got a 5000x5000 raw-zstd of uint16 (1 channel)"),
}


@pytest.mark.parametrize("case", sorted(DAMAGES))
def test_a_damaged_raw_zstd_cell_is_one_line_naming_shard_frame_and_column(datasets, tmp_path, case):
    import shutil

    root = Path(shutil.copytree(datasets["raw-zstd"], tmp_path / "copy"))
    column, make, said = DAMAGES[case]
    shard, frame = _damage(root, column, make)
    line = f"{shard}: episode 1 frame {frame} column {column}: {said}"
    with pytest.raises(BodyxError) as exc:
        for _ in Dataset.open(root).iter_frames([column]):
            pass
    assert str(exc.value).startswith(line) and "\n" not in str(exc.value), str(exc.value)
    assert any(p.startswith(line) for p in verify_dataset(root, deep=True))
    done = subprocess.run([sys.executable, "-m", "bodyx_eval.cli", "verify", "--deep", str(root)],
                          capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert done.returncode != 0 and "Traceback" not in done.stderr + done.stdout
    assert line in done.stdout + done.stderr


def test_an_unknown_codec_in_the_manifest_is_one_line(datasets, tmp_path):
    import shutil

    root = Path(shutil.copytree(datasets["raw-zstd"], tmp_path / "copy"))
    edit_manifest(root, lambda m: m.update(image_codec="qoi"))
    with pytest.raises(BodyxError, match=r"image_codec: expected one of png, raw-zstd, got 'qoi'$"):
        for _ in Dataset.open(root).iter_frames(["left_rgb"]):
            pass
    assert verify_dataset(root) == [f"{root / 'manifest.json'}: image_codec: expected one of png, raw-zstd, got 'qoi'"]


# ------------------------------------------------------------------ the generator's side
def test_a_non_png_codec_with_mcap_is_refused_in_one_line(tmp_path):
    done = run_generate(*SMALL, "--image-codec", "raw-zstd", "--format", "parquet,mcap",
                        "--out", str(tmp_path / "x"), check=False)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        "bodyx-generate: error: config key 'image_codec': expected png with the mcap format (MCAP shards carry "
        "PNG images for Foxglove and rerun), got 'raw-zstd'"]
    assert not (tmp_path / "x" / "manifest.json").exists()


def test_resume_with_another_codec_is_refused_like_another_config(datasets, tmp_path):
    import shutil

    root = Path(shutil.copytree(datasets["png"], tmp_path / "copy"))
    before = {p: p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}
    done = run_generate(*SMALL, "--image-codec", "raw-zstd", "--resume", "--out", str(root), check=False)
    assert done.returncode == 2 and "different config" in done.stderr, done.stderr
    assert {p: p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()} == before
    again = run_generate(*SMALL, "--image-codec", "png", "--resume", "--out", str(root), check=False)
    assert again.returncode == 0, again.stderr
