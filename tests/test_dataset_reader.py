"""The dataset reader and `bodyx-eval verify` against a real generated dataset and broken copies of it."""

from __future__ import annotations

import argparse
import io
import json
import re
import shutil
import tracemalloc
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from PIL import Image

from bodyx_eval.commands import verify as verify_command
from conftest import edit_manifest
from bodyx.contract import shard_path
from bodyx.files import sha256_file
from bodyx_eval.dataset import Dataset
from bodyx_eval.readers import READERS, decode_image
from bodyx_eval.readers.parquet import ParquetFrameSource
from bodyx_eval.errors import BodyxError
from bodyx_eval.verify import verify_dataset

IMAGES = ["left_rgb", "right_rgb", "left_depth", "left_mask", "right_mask"]


def one_line_naming(exc: pytest.ExceptionInfo, name: str) -> None:
    message = str(exc.value)
    assert "\n" not in message and name in message, message


# --- opening ---------------------------------------------------------------------------
def test_open_exposes_the_manifest(tiny_dataset):
    ds = Dataset.open(tiny_dataset)
    manifest = json.loads((tiny_dataset / "manifest.json").read_text())
    assert ds.root == tiny_dataset and ds.manifest == manifest
    assert ds.episodes == sorted(s["episode"] for s in manifest["shards"])
    assert ds.n_frames == manifest["totals"]["frames"]
    assert ds.joint_names == [j["name"] for j in manifest["robot"]["joints"]]
    assert set(ds.parts) == {int(k) for k in manifest["robot"]["parts"]}
    assert all({"name", "texture"} <= set(v) for v in ds.parts.values())
    assert isinstance(ds.cameras["K"], np.ndarray) and ds.cameras["K"].shape == (3, 3)


def test_missing_manifest_is_refused(copy):
    (copy / "manifest.json").unlink()
    with pytest.raises(BodyxError) as exc:
        Dataset.open(copy)
    one_line_naming(exc, "manifest.json")


@pytest.mark.parametrize("version, message", [("2.0", "newer"), ("one", "MAJOR.MINOR"), ("0.9", "predates")])
def test_unsupported_schema_versions_are_refused(copy, version, message):
    edit_manifest(copy, lambda m: m.update(schema_version=version))
    with pytest.raises(BodyxError, match=message) as exc:
        Dataset.open(copy)
    one_line_naming(exc, "manifest.json")


def test_a_newer_minor_schema_is_read(copy):
    edit_manifest(copy, lambda m: m.update(schema_version="1.7"))
    assert Dataset.open(copy).n_frames > 0


def test_a_missing_required_key_is_refused(copy):
    edit_manifest(copy, lambda m: m.pop("cameras"))
    with pytest.raises(BodyxError, match="cameras") as exc:
        Dataset.open(copy)
    one_line_naming(exc, "manifest.json")


def test_a_missing_shard_is_refused_naming_it(copy):
    shard = copy / "frames" / "episode-000001.parquet"
    shard.unlink()
    for verify in (True, False):
        with pytest.raises(BodyxError, match="missing") as exc:
            Dataset.open(copy, verify_checksums=verify)
        one_line_naming(exc, "episode-000001.parquet")


def test_a_changed_shard_is_refused_by_its_sha256(copy):
    shard = copy / "frames" / "episode-000002.parquet"
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    with pytest.raises(BodyxError, match="sha256") as exc:
        Dataset.open(copy)
    one_line_naming(exc, "episode-000002.parquet")
    Dataset.open(copy, verify_checksums=False)  # opening without hashing is allowed ...


def test_a_truncated_shard_fails_on_read_naming_it(copy):
    shard = copy / "frames" / "episode-000000.parquet"
    shard.write_bytes(shard.read_bytes()[:1000])
    ds = Dataset.open(copy, verify_checksums=False)
    with pytest.raises(BodyxError) as exc:
        list(ds.iter_frames(["left_rgb"]))
    one_line_naming(exc, "episode-000000.parquet")


# --- frames ----------------------------------------------------------------------------
def test_frames_stream_in_episode_frame_order_with_the_documented_types(tiny_dataset):
    ds = Dataset.open(tiny_dataset, verify_checksums=False)
    w, h = ds.cameras["width"], ds.cameras["height"]
    keys = []
    for frame in ds.iter_frames(["t_ns", "joints", "base_pose", "T_world_left", *IMAGES]):
        keys.append((frame["episode"], frame["frame"]))
        assert isinstance(frame["episode"], int) and isinstance(frame["t_ns"], int)
        assert frame["left_rgb"].shape == (h, w, 3) and frame["left_rgb"].dtype == np.uint8
        assert frame["right_rgb"].shape == (h, w, 3) and frame["right_rgb"].dtype == np.uint8
        for name in ("left_depth", "left_mask", "right_mask"):
            assert frame[name].shape == (h, w) and frame[name].dtype == np.uint16
        assert frame["joints"].shape == (len(ds.joint_names),)
        assert frame["base_pose"].shape == (3,) and frame["T_world_left"].shape == (16,)
    assert keys == sorted(keys) and len(keys) == ds.n_frames == len(set(keys))


def test_images_come_back_rgb_like_pil_decodes_them(tiny_dataset):
    ds = Dataset.open(tiny_dataset, verify_checksums=False)
    shard = tiny_dataset / ds.shards[0]["path"]
    raw = pq.read_table(shard, columns=["left_rgb", "left_mask"]).slice(0, 1).to_pylist()[0]
    frame = next(ds.iter_frames(["left_rgb", "left_mask"]))
    np.testing.assert_array_equal(frame["left_rgb"], np.asarray(Image.open(io.BytesIO(raw["left_rgb"])).convert("RGB")))
    np.testing.assert_array_equal(frame["left_mask"], np.asarray(Image.open(io.BytesIO(raw["left_mask"]))))


def test_only_the_requested_columns_are_decoded(tiny_dataset):
    frame = next(Dataset.open(tiny_dataset, verify_checksums=False).iter_frames(["left_mask"]))
    assert set(frame) == {"episode", "frame", "left_mask"}


def test_encoded_columns_are_the_stored_png_bytes(tiny_dataset):
    ds = Dataset.open(tiny_dataset, verify_checksums=False)
    stored = pq.read_table(tiny_dataset / ds.shards[0]["path"], columns=IMAGES).slice(0, 3).to_pylist()
    encoded = ["left_rgb", "left_depth", "right_mask"]
    pairs = zip(ds.iter_frames(IMAGES, encoded=encoded, max_frames=3), ds.iter_frames(IMAGES, max_frames=3), strict=True)
    for row, (frame, decoded) in zip(stored, pairs, strict=True):
        for name in IMAGES:
            if name in encoded:
                assert isinstance(frame[name], bytes) and frame[name] == row[name]
                np.testing.assert_array_equal(decode_image(name, frame[name]), decoded[name])
            else:
                np.testing.assert_array_equal(frame[name], decoded[name])
    with pytest.raises(BodyxError, match="joints not image column"):
        list(ds.iter_frames(["joints"], encoded=["joints"]))
    with pytest.raises(BodyxError, match="right_rgb not among the requested"):
        list(ds.iter_frames(["left_rgb"], encoded=["right_rgb"]))


def test_episode_selection_and_max_frames(tiny_dataset):
    ds = Dataset.open(tiny_dataset, verify_checksums=False)
    last = ds.episodes[-1]
    frames = list(ds.iter_frames(["joints"], episodes=[last]))
    assert {f["episode"] for f in frames} == {last}
    assert len(list(ds.iter_frames(["joints"], max_frames=7))) == 7
    with pytest.raises(BodyxError, match="no episode"):
        list(ds.iter_frames(["joints"], episodes=[999]))
    with pytest.raises(BodyxError, match="unknown column"):
        list(ds.iter_frames(["left_rgb", "colour"]))


def test_joints_reads_the_same_values_as_the_frames(tiny_dataset):
    ds = Dataset.open(tiny_dataset, verify_checksums=False)
    joints = ds.joints()
    assert joints.shape == (ds.n_frames, len(ds.joint_names)) and joints.dtype == np.float64
    np.testing.assert_array_equal(joints, np.stack([f["joints"] for f in ds.iter_frames(["joints"])]))


def test_streaming_memory_does_not_grow_with_frames(tiny_dataset):
    ds = Dataset.open(tiny_dataset, verify_checksums=False)

    def peak(episodes) -> int:
        frames = ds.iter_frames(IMAGES, episodes=episodes)
        next(frames)  # first-use imports and caches are not the stream's memory
        tracemalloc.start()
        arrow = 0
        for _ in frames:
            arrow = max(arrow, pa.total_allocated_bytes())
        python = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        return python + arrow

    one, three = peak(ds.episodes[:1]), peak(ds.episodes)
    shard_bytes = sum(s["bytes"] for s in ds.shards)
    assert three < 1.5 * one + 256 * 1024, (one, three)
    assert three < shard_bytes  # never the whole dataset in memory


# --- formats ---------------------------------------------------------------------------
class _OtherFormat(ParquetFrameSource):
    """A second registered format (the same bytes under another name) to test the choice."""

    format = "other"


def test_preferred_format_chooses_among_shards_of_one_episode(copy):
    READERS.register(_OtherFormat)   # again a no-op: the registry refuses only a different "other"
    (copy / "other").mkdir()   # the contract places an "other" shard at other/episode-NNNNNN.other
    for shard in (copy / "frames").glob("episode-*.parquet"):
        shutil.copy(shard, copy / "other" / shard.with_suffix(".other").name)
    edit_manifest(copy, lambda m: m["shards"].extend([dict(s, format="other", path=shard_path("other", s["episode"]))
                                                      for s in m["shards"]]))
    assert {s["format"] for s in Dataset.open(copy).shards} == {"parquet"}
    other = Dataset.open(copy, prefer_format="other")
    assert {s["format"] for s in other.shards} == {"other"} and other.n_frames == Dataset.open(copy).n_frames
    with pytest.raises(BodyxError, match="no reader for shard format 'nope'"):
        Dataset.open(copy, prefer_format="nope")


def test_a_format_without_a_reader_is_refused(copy):
    edit_manifest(copy, lambda m: [s.update(format="hdf5") for s in m["shards"]])
    with pytest.raises(BodyxError, match="hdf5") as exc:
        Dataset.open(copy)
    one_line_naming(exc, "manifest.json")


# --- verify ----------------------------------------------------------------------------
def run_verify(path: Path, capsys, *options: str) -> tuple[int, list[str]]:
    parser = argparse.ArgumentParser()
    verify_command.register(parser.add_subparsers())
    args = parser.parse_args(["verify", str(path), "--no-progress", *options])
    code = args.func(args)
    return code, capsys.readouterr().out.splitlines()


def test_verify_passes_a_generated_dataset(tiny_dataset, capsys):
    assert verify_dataset(tiny_dataset) == []
    code, out = run_verify(tiny_dataset, capsys)
    assert code == 0 and "OK" in out[0] and out[-1].startswith("checked: ") and "--deep" in out[-1]


def rewrite_shard(root: Path, index: int, change) -> Path:
    """Rewrite shard `index` with `change(table) -> table`, keeping its schema metadata and
    page checksums, and record its new sha256 and size: damage the checksums cannot see."""
    shard = root / "frames" / f"episode-{index:06d}.parquet"
    table = change(pq.read_table(shard))
    pq.write_table(table, shard, write_page_checksum=True)
    edit_manifest(root, lambda m: m["shards"][index].update(sha256=sha256_file(shard), bytes=shard.stat().st_size))
    return shard


def _replace_cell(table: pa.Table, column: str, row: int, value: bytes) -> pa.Table:
    values = table.column(column).to_pylist()
    values[row] = value
    i = table.schema.get_field_index(column)
    return table.set_column(i, table.schema.field(i), pa.array(values, pa.binary()))


def _png(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(array).save(buffer, format="PNG")
    return buffer.getvalue()


def test_deep_verify_finds_damaged_images_past_the_first_row(copy, capsys):
    cameras = json.loads((copy / "manifest.json").read_text())["cameras"]
    height, width = cameras["height"], cameras["width"]
    bad_mask = np.full((height, width), 99, dtype=np.uint16)             # a part robot.parts does not list
    small_rgb = np.zeros((height // 2, width, 3), dtype=np.uint8)         # the wrong size
    shard = rewrite_shard(copy, 1, lambda t: _replace_cell(_replace_cell(t, "left_mask", 7, _png(bad_mask)),
                                                           "right_rgb", 12, _png(small_rgb)))
    assert verify_dataset(copy) == []                                     # row 0 is fine: plain verify passes
    problems = verify_dataset(copy, deep=True)
    assert f"{shard}: episode 1 frame 7 column left_mask: expected mask values 0, 1, 2, 3 (0 = world, the rest " \
           f"robot.parts keys), got 99 ({width * height} px)" in problems, problems
    assert f"{shard}: episode 1 frame 12 column right_rgb: expected a {width}x{height} PNG of uint8 (3 channels), " \
           f"got a {width}x{height // 2} PNG of uint8 (3 channels)" in problems, problems
    code, out = run_verify(copy, capsys, "--deep")
    assert code == 1 and out[-1] == f"{copy}: {len(problems)} problem(s)"


def test_deep_verify_reports_an_undecodable_image_in_one_line(copy):
    shard = rewrite_shard(copy, 2, lambda t: _replace_cell(t, "left_depth", 30, b"not a png"))
    problems = verify_dataset(copy, deep=True)
    assert problems == [f"{shard}: episode 2 frame 30 column left_depth: expected a 96x72 PNG of uint16 (1 channel), "
                        f"got 9 bytes that are not an image (starting 6e6f74206120706e)"], problems


def test_a_page_failing_its_checksum_is_one_line_naming_the_shard(copy, capsys):
    """Bytes flipped inside a data page, the sha256 updated to match: only the page
    checksum can tell. verify names the shard in one line instead of a traceback."""
    shard = copy / "frames" / "episode-000000.parquet"
    pf = pq.ParquetFile(shard)
    column = pf.metadata.row_group(0).column(pf.schema_arrow.get_field_index("left_rgb"))
    start = column.data_page_offset
    data = bytearray(shard.read_bytes())
    for k in range(start + 64, start + 64 + 256):   # inside the first page's values
        data[k] ^= 0xFF
    shard.write_bytes(bytes(data))
    edit_manifest(copy, lambda m: m["shards"][0].update(sha256=sha256_file(shard)))
    for deep in (False, True):
        problems = verify_dataset(copy, deep=deep)
        assert len(problems) == 1 and str(shard) in problems[0] and "\n" not in problems[0], problems
    code, out = run_verify(copy, capsys, "--deep")
    assert code == 1 and str(shard) in out[0]


def test_verify_lists_every_problem(copy, capsys):
    (copy / "frames" / "episode-000000.parquet").unlink()
    corrupt = copy / "frames" / "episode-000001.parquet"
    corrupt.write_bytes(corrupt.read_bytes()[:-10] + b"0123456789")
    edit_manifest(copy, lambda m: m["shards"][2].update(rows=39))   # 41 > frames_per_episode: the schema's
    problems = verify_dataset(copy)
    text = "\n".join(problems)
    assert "episode-000000.parquet: missing" in text
    assert "episode-000001.parquet: sha256 differs" in text
    assert "episode-000002.parquet: 40 rows, the manifest says 39" in text
    assert "totals.frames" in text
    code, out = run_verify(copy, capsys)
    assert code == 1 and len(out) == len(problems) + 1


def test_verify_checks_the_parquet_schema_against_the_contract(copy):
    shard = copy / "frames" / "episode-000001.parquet"
    table = pq.read_table(shard)
    table = table.set_column(
        table.schema.get_field_index("joints"),
        "joints",
        pa.array(table.column("joints").to_pylist(), pa.list_(pa.float64())),
    ).replace_schema_metadata({})
    pq.write_table(table, shard)
    edit_manifest(copy, lambda m: m["shards"][1].update(sha256=sha256_file(shard), bytes=shard.stat().st_size))
    text = "\n".join(verify_dataset(copy))
    assert re.search(r"column joints is list<\w+: double>, expected fixed_size_list<\w+: float>\[6\]", text)
    assert "bodyx.schema_version" in text


def test_verify_reports_a_bad_manifest_and_the_cli_refuses_a_non_directory(copy, tmp_path, capsys):
    edit_manifest(copy, lambda m: m.update(schema_version="3.1"))
    problems = verify_dataset(copy)
    assert len(problems) == 1 and "newer" in problems[0]
    with pytest.raises(BodyxError, match="not a directory"):
        run_verify(tmp_path / "absent", capsys)


def test_a_linked_dataset_has_one_name_everywhere(tiny_dataset, tmp_path):
    from bodyx_eval.ablation import dataset_label

    link = tmp_path / "linked-copy"
    link.symlink_to(tiny_dataset.resolve(), target_is_directory=True)
    assert Dataset.open(link).name == dataset_label(link) == "linked-copy"
    assert Dataset.open(tiny_dataset).name == dataset_label(tiny_dataset) == tiny_dataset.name
