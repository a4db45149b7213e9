"""The dataset's frames as a rerun recording: world, cameras, images, masks, joints.

Layout (world frame z up, cameras with OpenCV axes, as the dataset contract has them):

    world                      ViewCoordinates, AnnotationContext (mask value -> part name
                               and an opaque colour: the world dark, each part saturated)
    world/base                 Transform3D of the mobile base (from `base_pose`)
    world/left_camera          Transform3D (T_world_left) + Pinhole
    world/left_camera/rgb      EncodedImage (PNG)
    world/left_camera/depth    DepthImage (mm, meter=1000: read in metres; turbo over
                               DEPTH_RANGE_M, see `depth_range_m`)
    world/left_camera/mask     SegmentationImage
    world/right_camera         Transform3D (T_world_left @ left_to_right) + Pinhole
    world/right_camera/rgb, world/right_camera/mask
    world/left_depth_points    Points3D: the left depth in the world, coloured by RGB
    joints/<name>              Scalars, one series per joint, named, each its own colour
    legend/robot_parts/...     a swatch and the name of each mask class (bodyx_eval.view.legend)
    posture/...                the posture on the cell grid (bodyx_eval.view.posture)

Timelines: `frame` (the frame's index over the whole dataset, so it is the same number
whatever subset is viewed) and `episode`. Everything per-frame is sent with
`send_columns` in batches: one call per entity per batch instead of one `log` per
entity per frame, which is what makes thousands of frames cheap. The colour images are
logged as the dataset's own PNG bytes (`iter_frames(encoded=...)`): decoding them only to
re-encode them was about half the viewer's CPU, and the PNG bytes are what keeps a
recording small (tests/test_view.py compares it with the decoded images logged as
`Image`); only the left one is decoded, for the point cloud's colours. Masks and depth
stay raw: `SegmentationImage` has no encoded form, and rerun 0.41's `EncodedDepthImage`
is marked unstable, its `meter` documented the other way round from `DepthImage`'s.
`stride` K keeps every K-th selected frame: consecutive frames are independent random
postures, so thinning them loses no motion, only visits.
"""
from __future__ import annotations

import itertools
import os
from collections.abc import Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from bodyx.contract import MASK_PART_COLOURS, MASK_WORLD_COLOUR
from bodyx_eval.dataset import Dataset
from bodyx_eval.readers import decode_image
from bodyx_eval.view import legend
from bodyx_eval.view.pointcloud import depth_cloud
from bodyx_eval.view.dense import DenseTrack
from bodyx_eval.view.posture import PostureTrack

WORLD = "world"
BASE = "world/base"
CAMERAS = {"left": "world/left_camera", "right": "world/right_camera"}
POINTS = "world/left_depth_points"
JOINTS = "joints"
LEGEND = "legend/robot_parts"
LEGEND_STEP = 1.0  # legend rows apart (view units)
COLUMNS = ("joints", "base_pose", "T_world_left", "left_rgb", "right_rgb", "left_depth", "left_mask", "right_mask")
ENCODED = ("left_rgb", "right_rgb")  # read as PNG bytes and logged as they are

BATCH_FRAMES = 64  # rows per send_columns call: large enough to amortise, small enough for memory
DEPTH_COLORMAP = "turbo"
DEPTH_SAMPLE_FRAMES = 16   # frames whose depth sets the colour range
DEPTH_STEP_M = 0.5         # the range's top rounded up to this
WORKERS = min(4, os.cpu_count() or 1)
# The contract's mask colours (the MCAP shards' colour-coded masks use the same), opaque.
WORLD_COLOUR = (*MASK_WORLD_COLOUR, 255)
PART_COLOURS = [(*colour, 255) for colour in MASK_PART_COLOURS]
# tab10: one clearly different colour per joint series.
JOINT_COLOURS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
                 (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]


def joint_entity(name: str) -> str:
    return f"{JOINTS}/{rr.escape_entity_path_part(name)}"


def depth_range_m(dataset: Dataset, episodes: Iterable[int] | None = None) -> tuple[float, float]:
    """The depth colour range in metres: 0 to the 99th percentile of the valid depth of
    the first frames shown, rounded up to DEPTH_STEP_M. The camera's `far` (20 m by
    default) would put a 5 m room in one colour."""
    depth = [f["left_depth"] for f in dataset.iter_frames(["left_depth"], episodes=episodes,
                                                          max_frames=DEPTH_SAMPLE_FRAMES)]
    valid = np.concatenate([d[d > 0].ravel() for d in depth]) if depth else np.zeros(0)
    if not len(valid):
        return 0.0, float(dataset.cameras["far"])
    top = float(np.percentile(valid, 99)) / 1000.0
    return 0.0, max(DEPTH_STEP_M, float(np.ceil(top / DEPTH_STEP_M) * DEPTH_STEP_M))


def log_static(rec: rr.RecordingStream, dataset: Dataset, encoded: bool = True,
               depth_range: tuple[float, float] | None = None) -> None:
    """What does not change over time: axes, the mask classes and legend, intrinsics, series.
    `encoded` False: the colour images are raw `Image`s (their format is logged here)."""
    cameras = dataset.cameras
    rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(WORLD, rr.AnnotationContext(annotation_classes(dataset.parts)), static=True)
    log_legend(rec, dataset.parts)
    rec.log(BASE, rr.TransformAxes3D(0.3), static=True)
    for entity in CAMERAS.values():
        rec.log(
            entity,
            rr.Pinhole(
                image_from_camera=cameras["K"],
                resolution=[cameras["width"], cameras["height"]],
                camera_xyz=rr.ViewCoordinates.RDF,
                image_plane_distance=0.25,
            ),
            static=True,
        )
    width, height = int(cameras["width"]), int(cameras["height"])
    low, high = depth_range if depth_range is not None else depth_range_m(dataset)
    rec.log(f"{CAMERAS['left']}/depth", rr.DepthImage.from_fields(
        format=rr.components.ImageFormat(width=width, height=height, channel_datatype="U16"),
        meter=1000.0, colormap=DEPTH_COLORMAP, depth_range=(low * 1000.0, high * 1000.0),   # in mm, as the pixels
    ), static=True)
    if not encoded:
        for side in CAMERAS:
            rec.log(f"{CAMERAS[side]}/rgb", rr.Image.from_fields(format=rr.components.ImageFormat(
                width=width, height=height, color_model="RGB", channel_datatype="U8")), static=True)
    mask_type = "U8" if max(dataset.parts, default=0) < 256 else "U16"
    for side in CAMERAS:
        rec.log(f"{CAMERAS[side]}/mask", rr.SegmentationImage.from_fields(
            format=rr.components.ImageFormat(width=width, height=height, channel_datatype=mask_type),
            opacity=1.0,
        ), static=True)
    for j, name in enumerate(dataset.joint_names):
        colour = JOINT_COLOURS[j % len(JOINT_COLOURS)]
        rec.log(joint_entity(name), rr.SeriesLines(names=[name], colors=[colour]), static=True)


def mask_classes(parts: dict[int, dict[str, Any]]) -> list[tuple[int, str, tuple[int, int, int, int]]]:
    """(mask value, label, RGBA): 0 = the world, k = robot part k (name and texture)."""
    classes = [(0, "world", WORLD_COLOUR)]
    for k, part in sorted(parts.items()):
        classes.append((k, f"{part['name']} ({part.get('texture', '?')})", PART_COLOURS[(k - 1) % len(PART_COLOURS)]))
    return classes


def annotation_classes(parts: dict[int, dict[str, Any]]) -> list[rr.AnnotationInfo]:
    """The mask classes as rerun reads them: every mask is coloured and named by these."""
    return [rr.AnnotationInfo(id=k, label=label, color=colour) for k, label, colour in mask_classes(parts)]


def log_legend(rec: rr.RecordingStream, parts: dict[int, dict[str, Any]]) -> None:
    """The mask classes' colours and names for the legend view: without it the part names
    are seen only by hovering a mask."""
    entries = [(label, colour) for _, label, colour in mask_classes(parts)]
    legend.log_legend(rec, LEGEND, entries, x=0.0, top=0.0, step=LEGEND_STEP)


def legend_bounds(n_classes: int) -> tuple[tuple[float, float], tuple[float, float]]:
    """(x range, y range) of the legend view."""
    return legend.bounds(n_classes, x=0.0, top=0.0, step=LEGEND_STEP, half_width=1.0)


def log_frames(
    rec: rr.RecordingStream,
    dataset: Dataset,
    episodes: Iterable[int] | None = None,
    max_frames: int | None = None,
    voxel_m: float = 0.05,
    progress: bool = True,
    posture: PostureTrack | None = None,
    dense: DenseTrack | None = None,
    stride: int = 1,
    encoded: bool = True,
) -> int:
    """Send every `stride`-th selected frame, at most `max_frames` of them (and, with
    `posture`, the posture on the cell grid; with `dense`, its predicted body mask and
    agreement); returns the number of frames sent. `encoded` False sends the colour
    images decoded (`log_static` with the same `encoded` gives them their format)."""
    offsets = _global_offsets(dataset)
    episodes = None if episodes is None else list(episodes)
    total = sum(int(s["rows"]) for s in dataset.shards if episodes is None or int(s["episode"]) in episodes)
    total = -(-total // stride)
    total = total if max_frames is None else min(total, max_frames)
    cameras = dataset.cameras
    left_to_right = np.eye(4)
    left_to_right[:3, 3] = cameras.get("left_to_right", [float(cameras["baseline"]), 0.0, 0.0])
    read = None if max_frames is None else (max_frames - 1) * stride + 1
    frames = itertools.islice(dataset.iter_frames(COLUMNS, episodes=episodes, max_frames=read,
                                                  encoded=ENCODED if encoded else ()), 0, None, stride)
    prepare = partial(_prepare, cameras=cameras, voxel_m=voxel_m, root=dataset.root)
    sent = 0
    # Decoding the left PNG and the point clouds run in threads (cv2 and open3d release
    # the GIL) while the main thread reads the next batch; batches are sent in order.
    with tqdm(total=total, desc="recording", unit="frame", disable=not progress) as bar, \
            ThreadPoolExecutor(max_workers=WORKERS) as pool:
        pending: tuple[list[dict[str, Any]], list[Future]] | None = None
        for batch in _batches(frames, BATCH_FRAMES):
            work = [pool.submit(prepare, frame) for frame in batch]
            if pending is not None:
                sent += _send_batch(rec, *pending, offsets, left_to_right, dataset, posture, dense, encoded)
                bar.update(len(pending[0]))
            pending = (batch, work)
        if pending is not None:
            sent += _send_batch(rec, *pending, offsets, left_to_right, dataset, posture, dense, encoded)
            bar.update(len(pending[0]))
    return sent


def _prepare(frame: dict[str, Any], cameras: dict[str, Any], voxel_m: float, root: Path) -> dict[str, Any]:
    """The per-frame work that is not just copying arrays: the coloured point cloud."""
    T_left = np.asarray(frame["T_world_left"], dtype=np.float64).reshape(4, 4)
    rgb = frame["left_rgb"]
    if not isinstance(rgb, np.ndarray):   # PNG bytes (`encoded`)
        rgb = decode_image("left_rgb", rgb, f"{root} episode {frame['episode']} frame {frame['frame']}")
    points, colours = depth_cloud(frame["left_depth"], rgb, cameras["K"], T_left, float(cameras["far"]), voxel_m)
    return {"points": points, "colours": colours}


def _send_batch(
    rec: rr.RecordingStream,
    batch: list[dict[str, Any]],
    work: list[Future],
    offsets: dict[int, int],
    left_to_right: np.ndarray,
    dataset: Dataset,
    posture: PostureTrack | None,
    dense: DenseTrack | None,
    encoded: bool = True,
) -> int:
    """One `send_columns` per entity for the whole batch; returns the batch size."""
    prepared = [w.result() for w in work]
    episode = np.array([f["episode"] for f in batch], dtype=np.int64)
    index = np.array([offsets[f["episode"]] + f["frame"] for f in batch], dtype=np.int64)
    times = [rr.TimeColumn("frame", sequence=index), rr.TimeColumn("episode", sequence=episode)]

    T_left = np.stack([np.asarray(f["T_world_left"], dtype=np.float64).reshape(4, 4) for f in batch])
    T_right = T_left @ left_to_right
    for entity, T in ((CAMERAS["left"], T_left), (CAMERAS["right"], T_right)):
        rec.send_columns(entity, times, rr.Transform3D.columns(translation=T[:, :3, 3], quaternion=_quaternions(T)))
    base = np.stack([np.asarray(f["base_pose"], dtype=np.float64) for f in batch])
    yaw = Rotation.from_euler("z", base[:, 2:3]).as_quat()
    translation = np.column_stack([base[:, 0], base[:, 1], np.zeros(len(batch))])
    rec.send_columns(BASE, times, rr.Transform3D.columns(translation=translation, quaternion=yaw))

    mask_type = np.uint8 if max(dataset.parts, default=0) < 256 else np.uint16
    for side in CAMERAS:
        if encoded:
            blobs = [f[f"{side}_rgb"] for f in batch]
            rec.send_columns(f"{CAMERAS[side]}/rgb", times,
                             rr.EncodedImage.columns(blob=blobs, media_type=["image/png"] * len(blobs)))  # fmt: skip
        else:
            pixels = np.stack([f[f"{side}_rgb"] for f in batch]).astype(np.uint8)
            rec.send_columns(f"{CAMERAS[side]}/rgb", times, rr.Image.columns(buffer=pixels.reshape(len(batch), -1)))
        masks = np.stack([f[f"{side}_mask"] for f in batch]).astype(mask_type)
        rec.send_columns(f"{CAMERAS[side]}/mask", times,
                         rr.SegmentationImage.columns(buffer=masks.reshape(len(batch), -1).view(np.uint8)))  # fmt: skip
    depth = np.stack([f["left_depth"] for f in batch]).astype("<u2")
    rec.send_columns(f"{CAMERAS['left']}/depth", times,
                     rr.DepthImage.columns(buffer=depth.reshape(len(batch), -1).view(np.uint8)))  # fmt: skip

    rec.send_columns(
        POINTS,
        times,
        rr.Points3D.columns(
            positions=np.concatenate([p["points"] for p in prepared]),
            colors=np.concatenate([p["colours"] for p in prepared]),
        ).partition([len(p["points"]) for p in prepared]),
    )

    joints = np.stack([np.asarray(f["joints"], dtype=np.float64) for f in batch])
    for j, name in enumerate(dataset.joint_names):
        rec.send_columns(joint_entity(name), times, rr.Scalars.columns(scalars=joints[:, j]))
    if posture is not None:
        posture.send(rec, times, joints, episode)
    if dense is not None:
        dense.send(rec, times, index, np.stack([f["left_mask"] for f in batch]) > 0)
    return len(batch)


def _quaternions(T: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(T[:, :3, :3]).as_quat()  # x, y, z, w: rerun's order


def _global_offsets(dataset: Dataset) -> dict[int, int]:
    """Episode -> global index of its first frame, over the whole dataset."""
    offsets, start = {}, 0
    for shard in sorted(dataset.shards, key=lambda s: int(s["episode"])):
        offsets[int(shard["episode"])] = start
        start += int(shard["rows"])
    return offsets


def _batches(frames: Iterator[dict[str, Any]], size: int) -> Iterator[list[dict[str, Any]]]:
    batch: list[dict[str, Any]] = []
    for frame in frames:
        batch.append(frame)
        if len(batch) == size:
            yield batch
            batch = []
    if batch:
        yield batch
