"""Every reader checks every decoded image and every row's episode against the contract as
it reads, and `verify --deep` reads every column with its checksums.

Each case damages a real generated dataset with real files (PNGs and JPEGs written with
OpenCV, pages with flipped bytes) and reseals the shard: the manifest's sha256 and bytes
are recomputed, so only a content check can catch it. Bad input must be one line naming
the shard, the episode and frame and the column and what was expected; `ablate` exits 2
with that line and no traceback.
"""
from __future__ import annotations

import json
import shutil
import struct
import subprocess
import sys
import zlib
from pathlib import Path
from typing import Callable

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from bodyx.files import sha256_file
from bodyx_eval.dataset import Dataset
from bodyx_eval.errors import BodyxError
from bodyx_eval.readers import decode_image
from bodyx_eval.readers.base import ImageContract, check_png
from bodyx_eval.verify import verify_dataset
from conftest import ROOT, edit_manifest

EPISODE, ROW = 1, 5   # the damaged cell: past the first row, so a first-row check cannot see it
IMAGES = ["left_rgb", "right_rgb", "left_depth", "left_mask", "right_mask"]


def shard_file(root: Path, episode: int) -> Path:
    return root / "frames" / f"episode-{episode:06d}.parquet"


def reseal(root: Path, episode: int) -> None:
    """Record the shard's new sha256 and size in the manifest: damage the checksum gate cannot see."""
    shard = shard_file(root, episode)
    edit_manifest(root, lambda m: next(s for s in m["shards"] if s["path"].endswith(shard.name)).update(
        sha256=sha256_file(shard), bytes=shard.stat().st_size))


def replace_cell(root: Path, column: str, make: Callable[[np.ndarray], bytes]) -> Path:
    """Replace one image cell of episode EPISODE, row ROW, with `make(decoded original)`;
    the shard is rewritten with its schema metadata and page checksums, and resealed."""
    shard = shard_file(root, EPISODE)
    table = pq.read_table(shard)
    values = table.column(column).to_pylist()
    original = cv2.imdecode(np.frombuffer(values[ROW], np.uint8), cv2.IMREAD_UNCHANGED)
    values[ROW] = make(original)
    i = table.schema.get_field_index(column)
    pq.write_table(table.set_column(i, table.schema.field(i), pa.array(values, pa.binary())), shard,
                   write_page_checksum=True)
    reseal(root, EPISODE)
    return shard


def png(image: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".png", image)
    assert ok
    return data.tobytes()


def jpeg(image: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".jpg", image)
    assert ok
    return data.tobytes()


def _with_label_9(mask: np.ndarray) -> bytes:
    mask = mask.copy()
    mask[10:13, 20:24] = 9   # 12 pixels of a part robot.parts does not have
    return png(mask)


EXPECT_RGB = "expected a 96x72 PNG of uint8 (3 channels)"
EXPECT_16 = "expected a 96x72 PNG of uint16 (1 channel)"
# (column, damage, what the line says after "column C: ")
DAMAGES = {
    "rgb_95x72": ("left_rgb", lambda im: png(im[:, :95]), f"{EXPECT_RGB}, got a 95x72 PNG of uint8 (3 channels)"),
    "rgb_jpeg": ("left_rgb", jpeg, f"{EXPECT_RGB}, got JPEG bytes"),
    "mask_label_9": ("left_mask", _with_label_9,
                     "expected mask values 0, 1, 2, 3 (0 = world, the rest robot.parts keys), got 9 (12 px)"),
    "depth_8bit": ("left_depth", lambda im: png((im // 256).astype(np.uint8)),
                   f"{EXPECT_16}, got a 96x72 PNG of uint8 (1 channel)"),
    "depth_rgb": ("left_depth", lambda im: png(np.dstack([im, im, im])),
                  f"{EXPECT_16}, got a 96x72 PNG of uint16 (3 channels)"),
    "mask_rgba": ("right_mask", lambda im: png(np.dstack([im, im, im, im]).astype(np.uint8)),
                  f"{EXPECT_16}, got a 96x72 PNG of uint8 (4 channels)"),
}


def _cut(image: np.ndarray) -> bytes:
    data = png(image)
    return data[: len(data) // 2]


def _idat_flipped(image: np.ndarray) -> bytes:
    data = bytearray(png(image))
    start = bytes(data).index(b"IDAT") + 40    # inside the first IDAT chunk's compressed data
    for k in range(start, start + 8):
        data[k] ^= 0xFF
    return bytes(data)


def _claims_huge(image: np.ndarray) -> bytes:
    """A valid PNG whose IHDR (CRC recomputed) claims 100000x100000: refused from the header."""
    data = bytearray(png(image))
    struct.pack_into(">II", data, 16, 100_000, 100_000)
    struct.pack_into(">I", data, 29, zlib.crc32(bytes(data[12:29])))
    return bytes(data)


# Cells libpng would complain about on stderr before OpenCV gives up: refused first, in one line.
BROKEN_PNGS = {
    "cut": (_cut, "got a PNG cut short ("),
    "idat_crc": (_idat_flipped, "got a PNG whose 'IDAT' chunk fails its CRC"),
    "huge_header": (_claims_huge, "got a 100000x100000 PNG of uint8 (3 channels)"),
}


@pytest.mark.parametrize("case", sorted(BROKEN_PNGS))
def test_a_broken_png_is_one_line_and_nothing_else_on_stderr(copy, capfd, case):
    damage, said = BROKEN_PNGS[case]
    shard = replace_cell(copy, "left_rgb", damage)
    capfd.readouterr()
    with pytest.raises(BodyxError) as exc:
        for _ in Dataset.open(copy).iter_frames(["left_rgb"]):
            pass
    assert str(exc.value).startswith(f"{shard}: episode {EPISODE} frame {_frame_of_row(copy)} column left_rgb: "
                                     f"{EXPECT_RGB}, {said}"), str(exc.value)
    assert capfd.readouterr().err == ""          # no libpng line from C before ours


def _frame_of_row(root: Path) -> int:
    return int(pq.read_table(shard_file(root, EPISODE), columns=["frame"]).column("frame")[ROW].as_py())


@pytest.mark.parametrize("case", sorted(DAMAGES))
def test_every_reader_refuses_an_image_the_contract_does_not_allow(copy, case):
    column, damage, said = DAMAGES[case]
    shard = replace_cell(copy, column, damage)
    line = f"{shard}: episode {EPISODE} frame {_frame_of_row(copy)} column {column}: {said}"
    dataset = Dataset.open(copy)            # the sha256 matches: the checksum gate passes it
    with pytest.raises(BodyxError) as exc:
        for _ in dataset.iter_frames([column]):
            pass
    assert str(exc.value) == line
    assert line in verify_dataset(copy, deep=True)


@pytest.mark.parametrize("case", ["rgb_95x72", "rgb_jpeg"])
def test_an_encoded_image_is_checked_up_to_its_png_header(copy, case):
    """Bytes passed on undecoded (the viewer) are still refused if their header is wrong."""
    column, damage, said = DAMAGES[case]
    shard = replace_cell(copy, column, damage)
    with pytest.raises(BodyxError) as exc:
        for _ in Dataset.open(copy).iter_frames([column], encoded=[column]):
            pass
    assert str(exc.value) == f"{shard}: episode {EPISODE} frame {_frame_of_row(copy)} column {column}: {said}"


@pytest.mark.parametrize("case", ["rgb_95x72", "rgb_jpeg", "mask_label_9"])
@pytest.mark.integration   # a whole command end to end
def test_ablate_refuses_a_bad_image_past_the_first_frame_in_one_line(copy, tmp_path, case):
    column, damage, said = DAMAGES[case]
    shard = replace_cell(copy, column, damage)
    cmd = [sys.executable, "-m", "bodyx_eval.cli", "ablate", str(copy), "--out", str(tmp_path / "report"),
           "--quantizer", '{"name": "grid", "bins": [4, 3]}', "--classifiers", "paper", "--figures", "none",
           "--attributes", "luminance"]
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=600)
    line = f"{shard}: episode {EPISODE} frame {_frame_of_row(copy)} column {column}: {said}"
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr and done.stderr.count(str(shard)) == 1, done.stderr
    assert done.stderr.strip().splitlines()[-1] == f"bodyx-eval ablate: error: {line}"   # after the progress bar


def test_a_shard_copied_over_another_episode_is_refused_by_its_rows(copy):
    """Episode 0's shard copied over episode 1's and resealed: every row still says episode 0."""
    shutil.copyfile(shard_file(copy, 0), shard_file(copy, EPISODE))
    reseal(copy, EPISODE)
    shard = shard_file(copy, EPISODE)
    first = int(pq.read_table(shard, columns=["frame"]).column("frame")[0].as_py())
    line = (f"{shard}: episode 0 frame {first} column episode: expected {EPISODE} "
            f"(the manifest's episode for this shard), got 0")
    dataset = Dataset.open(copy)
    with pytest.raises(BodyxError) as exc:
        list(dataset.iter_frames(["joints"], episodes=[EPISODE]))
    assert str(exc.value) == line
    with pytest.raises(BodyxError) as exc:
        dataset.joints(episodes=[EPISODE])
    assert str(exc.value) == line
    assert verify_dataset(copy) == verify_dataset(copy, deep=True) == [line]   # the reader's line, once


@pytest.mark.parametrize("column", ["joints", "base_pose", "T_world_left"])
def test_deep_verify_reads_every_column_with_its_page_checksums(copy, column):
    """Bytes flipped in the last data page of a numeric column, the sha256 resealed: the
    page checksum is the only thing that can tell, and `--deep` must read that column."""
    shard = shard_file(copy, EPISODE)
    pf = pq.ParquetFile(shard)
    chunk = pf.metadata.row_group(0).column(pf.schema_arrow.get_field_index(column))
    end = (chunk.dictionary_page_offset or chunk.data_page_offset) + chunk.total_compressed_size
    data = bytearray(shard.read_bytes())
    for k in range(end - 6, end - 2):   # inside the last page's values
        data[k] ^= 0xFF
    shard.write_bytes(bytes(data))
    reseal(copy, EPISODE)
    with pytest.raises(OSError):   # the damage is what only a page checksum sees
        pq.ParquetFile(shard, page_checksum_verification=True).read(columns=[column])
    problems = verify_dataset(copy, deep=True)
    assert len(problems) == 1 and problems[0].startswith(f"{shard}: unreadable at row "), problems
    assert "\n" not in problems[0]
    with pytest.raises(BodyxError, match=f"^{shard}: unreadable"):
        list(Dataset.open(copy).iter_frames([column], episodes=[EPISODE]))


def test_the_png_header_and_the_decoded_array_agree(tiny_dataset):
    """`check_png` (no decode) accepts exactly what `decode_image` accepts on
    generated cells, and names the same wrong size for a damaged one."""
    contract = ImageContract.from_manifest(json.loads((tiny_dataset / "manifest.json").read_text()))
    table = pq.read_table(shard_file(tiny_dataset, 0), columns=IMAGES).slice(0, 2)
    for name in IMAGES:
        for cell in table.column(name).to_pylist():
            check_png(name, cell, "x", contract)
            decode_image(name, cell, "x", contract)
    small = png(np.zeros((72, 95), np.uint16))
    messages = []
    for check in (check_png, decode_image):
        with pytest.raises(BodyxError) as exc:
            check("left_depth", small, "x", contract)
        messages.append(str(exc.value))
    assert messages[0] == messages[1] == f"x column left_depth: {EXPECT_16}, got a 95x72 PNG of uint16 (1 channel)"


def test_mask_labels_that_are_not_contiguous_are_checked_by_value():
    """Parts {1, 3}: the value 2 lies below the largest label yet is no part's."""
    contract = ImageContract(4, 3, (0, 1, 3))
    mask = np.zeros((3, 4), np.uint16)
    mask[0, :2] = [1, 3]
    decode_image("left_mask", png(mask), "x", contract)
    mask[2, 3] = 2
    with pytest.raises(BodyxError, match=r"^x column left_mask: expected mask values 0, 1, 3 .*got 2 \(1 px\)$"):
        decode_image("left_mask", png(mask), "x", contract)


def _rewrite(root: Path, change: Callable[[pa.Table], pa.Table]) -> Path:
    shard = shard_file(root, EPISODE)
    pq.write_table(change(pq.read_table(shard)), shard, write_page_checksum=True)
    reseal(root, EPISODE)
    return shard


def _null_at(table: pa.Table, name: str, row: int) -> pa.Table:
    values = table.column(name).to_pylist()
    values[row] = None
    i = table.schema.get_field_index(name)
    return table.set_column(i, table.schema.field(i), pa.array(values, table.schema.field(i).type))


@pytest.mark.parametrize("name", ["episode", "left_mask", "t_ns", "T_world_left"])
def test_a_null_cell_is_one_line_naming_its_row(copy, name):
    """The Arrow types allow nulls, the contract does not: a null is refused, not converted."""
    shard = _rewrite(copy, lambda t: _null_at(t, name, ROW))
    line = f"{shard}: row {ROW} column {name}: expected a value, got null"
    with pytest.raises(BodyxError) as exc:
        list(Dataset.open(copy).iter_frames([name], episodes=[EPISODE]))
    assert str(exc.value) == line
    assert line in verify_dataset(copy, deep=True)


def test_a_column_of_another_type_is_refused_before_a_row_is_read(copy):
    def as_doubles(table: pa.Table) -> pa.Table:
        i = table.schema.get_field_index("base_pose")
        return table.set_column(i, "base_pose", pa.array(table.column(i).to_pylist(), pa.list_(pa.float64())))

    shard = _rewrite(copy, as_doubles)
    with pytest.raises(BodyxError) as exc:
        list(Dataset.open(copy).iter_frames(["base_pose"], episodes=[EPISODE]))
    assert str(exc.value).startswith(f"{shard}: column base_pose is list<")
    assert "expected fixed_size_list<" in str(exc.value) and "[3]" in str(exc.value)


def test_docs_state_the_contracts_png_signature_and_mask_rule():
    from bodyx.contract import PNG_SIGNATURE, mask_labels

    doc = (ROOT / "docs" / "DATASET.md").read_text(encoding="utf-8")
    assert f"`{PNG_SIGNATURE.hex(' ').upper()}`" in doc
    assert "`0` and the `parts` keys are the only valid labels" in doc
    assert mask_labels({"3": {}, "1": {}}) == (0, 1, 3)
