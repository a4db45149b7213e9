"""The fused 3-D body: the body pixels of many frames as one point cloud in the robot's
base frame, scored against points on the true robot geometry.

This is for display and scoring, never for the method (which sees neither depth nor
poses). Per frame, the pixels called body are lifted with the stereo depth the method
itself measures (the disparity attribute's whole-image SGBM match, Z = f·B/d, valid
pixels only) and placed with the recorded camera pose, `T_base_left = inv(T_world_base)
@ T_world_left`, where `T_world_base` comes from `base_pose` (x, y, yaw on the floor,
as the generator places the base).

Fusion is a vote on a voxel grid (`VOXEL_M`): a voxel is body if at least `MIN_VIEWS`
fused frames put a point in it, and it is represented by the mean of its points. A
plain union lets stereo's few wrong matches dominate: on the paper scene about 95 % of
the fine arm's valid pixels lie within 5 % of the true depth, but the right ones pile
up in the same few thousand voxels while each wrong one takes a voxel of its own, so a
union of 60 frames had most of its voxels tens of centimetres off.

Three clouds are fused from the same frames: the predicted masks (each frame's posture
cell's dense decisions) with stereo depth; the simulator's `left_mask` with stereo
depth, the reference, which carries all the error stereo and visibility bring, so what
the first adds is the masks' error; and `left_mask` with the simulator's depth, which
checks the placement itself (pose chain and surface sampling: millimetres).

The true robot is the dataset's own `robot.urdf` posed in PyBullet (DIRECT, no
rendering) at the recorded joints, with the base at the origin, and its visual
geometry (boxes and the textured links' meshes) sampled uniformly by area with open3d.
The fusion is rigid, so it is defined only while the body is: a dataset whose arm moves
(`robot.arm_moves`) gets no 3-D score. Scores per cloud (metres):

    accuracy      mean distance from a fused point to the true surface
    completeness  mean distance from a *seen* true point to the fused cloud, where seen
                  = inside some fused frame's image, in front of the camera and within
                  `SEEN_TOLERANCE_M` of the simulator's depth there on a robot pixel
                  (the back of the base is no one's to recover)
    chamfer       accuracy + completeness
    precision@τ, recall@τ: the shares within `TAU_M` in each direction.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from bodyx.files import atomic_path
from bodyx_eval.attributes import CentreRegion, get_attribute
from bodyx_eval.cells import PostureCells
from bodyx_eval.dataset import Dataset
from bodyx_eval.dense.masks import cell_masks
from bodyx_eval.dense.table import DenseTable
from bodyx_eval.errors import BodyxError
from bodyx_eval.verify import urdf_problems

if TYPE_CHECKING:
    import open3d as o3d

FUSED_FRAMES = 240        # frames fused, spread evenly over the dataset
VOXEL_M = 0.01            # the fusion's voxel
MIN_VIEWS = 3             # frames that must put a point in a voxel for it to be body
SURFACE_DENSITY = 40000   # true-surface samples per m² (one per 0.5 cm square)
SEEN_TOLERANCE_M = 0.02   # a true point is seen where the simulator's depth is within this
TAU_M = 0.02              # the distance of precision@τ / recall@τ
# The fused clouds: (mask, depth). The last one places the true masks with the simulator's
# depth, which isolates the placement (pose chain, sampling) from stereo's error.


class RigidBodyError(BodyxError):
    """The dataset's body is not rigid in the base frame (its arm moves): no fusion."""


SOURCES = {"predicted": ("predicted", "stereo"), "truth-mask": ("truth", "stereo"),
           "truth-mask-simulator-depth": ("truth", "simulator")}


@dataclass
class Body3D:
    """The fused clouds, the true surface and their scores (see the module docstring)."""

    clouds: dict[str, np.ndarray]    # source -> (n, 3) float32, base frame
    colours: dict[str, np.ndarray]   # source -> (n, 3) uint8, the left image's colours
    surface: np.ndarray              # (m, 3) float32, true robot surface, base frame
    surface_part: np.ndarray         # (m,) int16, the mask value where the point was seen, 0 if never
    seen: np.ndarray                 # (m,) bool, seen in some fused frame
    frames: int                      # frames fused
    scores: dict[str, dict[str, float]]

    def save(self, path: Path) -> None:
        arrays = {"surface": self.surface, "surface_part": self.surface_part, "seen": self.seen,
                  "frames": np.int64(self.frames)}
        for source in self.clouds:
            arrays[f"cloud_{source}"] = self.clouds[source]
            arrays[f"colours_{source}"] = self.colours[source]
            arrays[f"scores_{source}"] = np.array([self.scores[source][k] for k in SCORE_KEYS])
        with atomic_path(path, suffix=".npz") as tmp:
            np.savez_compressed(tmp, **arrays)

    @classmethod
    def load(cls, path: Path) -> "Body3D":
        with np.load(path) as f:
            sources = [k[len("cloud_"):] for k in f.files if k.startswith("cloud_")]
            return cls({s: f[f"cloud_{s}"] for s in sources}, {s: f[f"colours_{s}"] for s in sources},
                       f["surface"], f["surface_part"], f["seen"], int(f["frames"]),
                       {s: dict(zip(SCORE_KEYS, map(float, f[f"scores_{s}"]))) for s in sources})


SCORE_KEYS = ("accuracy", "completeness", "chamfer", "precision_tau", "recall_tau", "points")


def world_from_base(base_pose: np.ndarray) -> np.ndarray:
    """4×4 pose of the base on the floor: translation (x, y, 0), rotation yaw about z."""
    x, y, yaw = (float(v) for v in base_pose)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, 0], [0, 0, 0, 1]])


def lift(depth_m: np.ndarray, pixels: np.ndarray, K: np.ndarray, T: np.ndarray) -> np.ndarray:
    """(n, 3) points `T @ X_cam` of the pixels (H, W) bool at depth `depth_m` (H, W)."""
    v, u = np.nonzero(pixels)
    z = depth_m[v, u]
    x = (u - K[0, 2]) * z / K[0, 0]
    y = (v - K[1, 2]) * z / K[1, 1]
    return (np.c_[x, y, z] @ T[:3, :3].T + T[:3, 3]).astype(np.float32)


def robot_surface(ds: Dataset, joints: np.ndarray, density: float = SURFACE_DENSITY,
                  seed: int = 0) -> np.ndarray:
    """(m, 3) the URDF's visual geometry posed at `joints` (manifest order) with the base
    at the origin, sampled uniformly by area."""
    urdf = ds.root / str(ds.manifest["robot"].get("urdf", "robot.urdf"))   # inside the dataset (the schema)
    problems = urdf_problems(ds.root, urdf)   # and so must its meshes be, before PyBullet opens them
    if problems:
        raise BodyxError(problems[0])
    import pybullet as p   # here, not at the top: importing it prints a banner on stderr, which
                           # every command that imports this module would show before its one line
    import open3d as o3d   # here and in _cloud: a slow import that only fusing needs
    cid = p.connect(p.DIRECT)
    try:
        robot = p.loadURDF(str(urdf), useFixedBase=True, physicsClientId=cid)
        names = {p.getJointInfo(robot, j, physicsClientId=cid)[1].decode(): j
                 for j in range(p.getNumJoints(robot, physicsClientId=cid))}
        for name, value in zip(ds.joint_names, joints):
            p.resetJointState(robot, names[name], float(value), physicsClientId=cid)
        points = []
        o3d.utility.random.seed(seed)   # open3d's sampler draws from its own generator
        for shape in p.getVisualShapeData(robot, physicsClientId=cid):
            link, geometry, dims, filename, pos, orn = shape[1], shape[2], shape[3], shape[4], shape[5], shape[6]
            if geometry == p.GEOM_BOX:
                mesh = o3d.geometry.TriangleMesh.create_box(*dims).translate(-np.asarray(dims) / 2)
            elif geometry == p.GEOM_MESH:
                mesh = o3d.io.read_triangle_mesh(filename.decode())
            else:
                continue
            local = np.eye(4)
            local[:3, :3] = np.asarray(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
            local[:3, 3] = pos
            mesh.transform(_link_pose(p, robot, link, cid) @ local)
            n = max(int(round(mesh.get_surface_area() * density)), 1)
            cloud = mesh.sample_points_uniformly(n)
            points.append(np.asarray(cloud.points, dtype=np.float32))
    finally:
        p.disconnect(cid)
    if not points:
        raise BodyxError(f"{urdf}: no box or mesh visual to sample the robot's surface from")
    return np.concatenate(points)


def _link_pose(p: Any, robot: int, link: int, cid: int) -> np.ndarray:
    """4×4 pose of a link's frame (the base's for -1). The generator's links have their
    inertial origin at the link frame, so PyBullet's visual frames are relative to it."""
    if link < 0:
        pos, orn = p.getBasePositionAndOrientation(robot, physicsClientId=cid)
    else:
        state = p.getLinkState(robot, link, computeForwardKinematics=True, physicsClientId=cid)
        pos, orn = state[4], state[5]
    T = np.eye(4)
    T[:3, :3] = np.asarray(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
    T[:3, 3] = pos
    return T


def fuse_body(table: DenseTable, decisions: np.ndarray, frames: int = FUSED_FRAMES,
              voxel: float = VOXEL_M, min_views: int = MIN_VIEWS,
              on_frames: Callable[[int], None] | None = None) -> Body3D:
    """Fuse `frames` frames of the table's dataset (evenly spread, kept cells only) into
    the SOURCES clouds and score each; `on_frames(1)` per frame fused (progress)."""
    ds = Dataset.open(table.dataset, verify_checksums=False)
    if bool(ds.manifest.get("config", {}).get("robot", {}).get("arm_moves", False)):
        raise RigidBodyError(f"{ds.root}: the arm moves (robot.arm_moves), so the body is not rigid in the base "
                         f"frame and its frames cannot be fused into one 3-D body")
    cells = PostureCells.learn(ds, table.quantizer, table.params.get("episodes"), table.params.get("max_frames"))
    index = {int(c): i for i, c in enumerate(table.posture_ids)}
    frame_cell = np.array([index.get(int(c), -1) for c in cells.ids[cells.frame_cell]])
    usable = np.flatnonzero(frame_cell >= 0)
    chosen = set(usable[np.linspace(0, len(usable) - 1, min(frames, len(usable))).astype(int)].tolist())
    masks = cell_masks(table, decisions)
    K = np.asarray(ds.cameras["K"], dtype=np.float64).reshape(3, 3)
    fb = K[0, 0] * float(ds.cameras["baseline"])
    far = float(ds.cameras.get("far", np.inf))
    matcher = get_attribute("disparity", **table.params["attribute_params"].get("disparity", {}))
    matcher.prepare(ds.cameras, CentreRegion.centred(table.grid["width"], table.grid["height"], table.grid["size"]))

    joints = ds.joints(table.params.get("episodes"))[0]
    surface = robot_surface(ds, joints)
    surface_part = np.zeros(len(surface), dtype=np.int16)
    fused: dict[str, list[np.ndarray]] = {s: [] for s in SOURCES}
    colours: dict[str, list[np.ndarray]] = {s: [] for s in SOURCES}
    columns = ["left_rgb", "right_rgb", "left_mask", "left_depth", "base_pose", "T_world_left"]
    for n, frame in enumerate(ds.iter_frames(columns, episodes=table.params.get("episodes"),
                                             max_frames=len(frame_cell))):
        if n not in chosen:
            continue
        if on_frames is not None:
            on_frames(1)
        disparity, valid = matcher.disparity_image(frame)
        with np.errstate(divide="ignore"):
            depth = np.where(valid & (disparity > 0), fb / np.maximum(disparity, 1e-9), np.nan)
        T = np.linalg.inv(world_from_base(frame["base_pose"])) @ np.asarray(frame["T_world_left"]).reshape(4, 4)
        measured = np.isfinite(depth) & (depth < far)
        simulator = frame["left_depth"] / 1000.0
        pixels = {"predicted": masks[frame_cell[n]], "truth": frame["left_mask"] > 0}
        depths = {"stereo": (depth, measured), "simulator": (simulator, simulator > 0)}
        for source, (mask, kind) in SOURCES.items():
            z, ok = depths[kind]
            fused[source].append(lift(z, pixels[mask] & ok, K, T))
            colours[source].append(frame["left_rgb"][pixels[mask] & ok])
        part = _seen_part(surface, simulator, frame["left_mask"], K, T)
        surface_part = np.where(surface_part > 0, surface_part, part)

    seen = surface_part > 0
    clouds, cloud_colours, scores = {}, {}, {}
    surface_cloud = _cloud(surface)
    for source in SOURCES:
        clouds[source], cloud_colours[source] = vote(fused[source], colours[source], voxel, min_views)
        scores[source] = _scores(_cloud(clouds[source]), surface_cloud, surface[seen])
    return Body3D(clouds, cloud_colours, surface, surface_part, seen, len(chosen), scores)


def vote(points: list[np.ndarray], colours: list[np.ndarray], voxel: float,
         min_views: int) -> tuple[np.ndarray, np.ndarray]:
    """((n, 3) float32, (n, 3) uint8): the voxels that at least `min_views` of the
    frames' point sets (one array per frame) fall in, each as its points' mean position
    and colour."""
    if not points or not sum(len(x) for x in points):
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8)
    xyz = np.concatenate(points).astype(np.float64)
    rgb = np.concatenate(colours).astype(np.float64)
    frame = np.repeat(np.arange(len(points)), [len(x) for x in points])
    cells, voxel_of = np.unique(np.floor(xyz / voxel).astype(np.int64), axis=0, return_inverse=True)
    voxel_of = voxel_of.reshape(-1)
    views = np.bincount(np.unique(voxel_of * len(points) + frame) // len(points), minlength=len(cells))
    hits = np.bincount(voxel_of, minlength=len(cells))
    keep = views >= min_views
    sums = np.stack([np.bincount(voxel_of, weights=c, minlength=len(cells)) for c in (*xyz.T, *rgb.T)], axis=1)
    mean = sums[keep] / hits[keep, None]
    return mean[:, :3].astype(np.float32), np.clip(np.rint(mean[:, 3:]), 0, 255).astype(np.uint8)


def _seen_part(surface: np.ndarray, depth_m: np.ndarray, mask: np.ndarray, K: np.ndarray,
               T: np.ndarray) -> np.ndarray:
    """(m,) int16: the mask value at each surface point this frame's left camera sees
    (projected inside the image, in front, on a robot pixel, within SEEN_TOLERANCE_M of
    the simulator's depth there), 0 for the others."""
    inv = np.linalg.inv(T)
    cam = surface @ inv[:3, :3].T + inv[:3, 3]
    z = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.rint(K[0, 0] * cam[:, 0] / z + K[0, 2])
        v = np.rint(K[1, 1] * cam[:, 1] / z + K[1, 2])
    h, w = depth_m.shape
    inside = (z > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    part = np.zeros(len(surface), dtype=np.int16)
    ui, vi = u[inside].astype(int), v[inside].astype(int)
    close = np.abs(depth_m[vi, ui] - z[inside]) < SEEN_TOLERANCE_M
    part[inside] = np.where(close, mask[vi, ui], 0)
    return part


def _cloud(points: np.ndarray, colours: np.ndarray | None = None) -> o3d.geometry.PointCloud:
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))
    if colours is not None:
        cloud.colors = o3d.utility.Vector3dVector(colours.astype(np.float64) / 255.0)
    return cloud


def _scores(cloud: o3d.geometry.PointCloud, surface: o3d.geometry.PointCloud, seen: np.ndarray) -> dict[str, float]:
    """The module docstring's scores of one fused cloud (NaN where a side is empty)."""
    if len(cloud.points) == 0 or len(seen) == 0:
        return {"accuracy": np.nan, "completeness": np.nan, "chamfer": np.nan, "precision_tau": np.nan,
                "recall_tau": np.nan, "points": float(len(cloud.points))}
    to_surface = np.asarray(cloud.compute_point_cloud_distance(surface))
    to_cloud = np.asarray(_cloud(seen).compute_point_cloud_distance(cloud))
    return {"accuracy": float(to_surface.mean()), "completeness": float(to_cloud.mean()),
            "chamfer": float(to_surface.mean() + to_cloud.mean()), "precision_tau": float((to_surface < TAU_M).mean()),
            "recall_tau": float((to_cloud < TAU_M).mean()), "points": float(len(cloud.points))}


def body_rows(body: Body3D, dataset: str, scene: str) -> list[dict[str, Any]]:
    """One row per fused cloud, for the report's table and its mean over datasets."""
    return [{"dataset": dataset, "scene": scene, "source": source, "frames": body.frames,
             "surface_seen": float(body.seen.mean()), **body.scores[source]} for source in body.clouds]
