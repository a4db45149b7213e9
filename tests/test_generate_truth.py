"""Ground truth is right: masks reproject onto the robot's geometry, depth agrees with
stereo, and the Parquet files follow docs/DATASET.md when read with pyarrow alone."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pybullet as p

# The documented schema, written out independently of the generator's code.
DOC_SCHEMA = {
    "episode": pa.int32(), "frame": pa.int32(), "t_ns": pa.int64(),
    "joints": pa.list_(pa.float32(), 6), "base_pose": pa.list_(pa.float32(), 3),
    "left_rgb": pa.binary(), "right_rgb": pa.binary(), "left_depth": pa.binary(),
    "left_mask": pa.binary(), "right_mask": pa.binary(), "T_world_left": pa.list_(pa.float64(), 16),
}


def rows(root: Path, episode: int = 0) -> list[dict]:
    return pq.read_table(root / "frames" / f"episode-{episode:06d}.parquet").to_pylist()


def decode(b: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_UNCHANGED)


def test_parquet_schema_with_pyarrow_alone(tiny_dataset):
    m = json.loads((tiny_dataset / "manifest.json").read_text())
    for shard in m["shards"]:
        f = pq.ParquetFile(tiny_dataset / shard["path"])
        schema = f.schema_arrow
        assert {n: schema.field(n).type for n in schema.names} == DOC_SCHEMA
        assert schema.metadata[b"bodyx.schema_version"] == b"1.1"
        assert f.metadata.num_rows == shard["rows"]
    r = rows(tiny_dataset)[0]
    h, w = m["cameras"]["height"], m["cameras"]["width"]
    assert decode(r["left_rgb"]).shape == (h, w, 3) and decode(r["left_rgb"]).dtype == np.uint8
    for col in ("left_depth", "left_mask", "right_mask"):
        img = decode(r[col])
        assert img.shape == (h, w) and img.dtype == np.uint16, col
    assert set(np.unique(decode(r["left_mask"]))) <= {0, 1, 2, 3}
    assert [x["frame"] for x in rows(tiny_dataset)] == list(range(40))


def _link_boxes(root: Path, joints: list[float], base_pose: list[float], joint_names: list[str]):
    """Each robot link's visual boxes as (part id, world->link 4x4, lo, hi), from robot.urdf."""
    from generate.robot import LINK_PARTS

    cid = p.connect(p.DIRECT)
    try:
        robot = p.loadURDF(str(root / "robot.urdf"), useFixedBase=True, physicsClientId=cid)
        x, y, yaw = base_pose
        p.resetBasePositionAndOrientation(robot, [x, y, 0], p.getQuaternionFromEuler([0, 0, yaw]), physicsClientId=cid)
        link_names = {-1: "base"}
        for j in range(p.getNumJoints(robot, physicsClientId=cid)):
            info = p.getJointInfo(robot, j, physicsClientId=cid)
            link_names[j] = info[12].decode()
            name = info[1].decode()
            if name in joint_names:
                p.resetJointState(robot, j, joints[joint_names.index(name)], physicsClientId=cid)
        boxes = []
        for vis in p.getVisualShapeData(robot, physicsClientId=cid):
            link, geom, dims, fname, lpos, lorn = vis[1], vis[2], vis[3], vis[4], vis[5], vis[6]
            if link == -1:
                pos, orn = p.getBasePositionAndOrientation(robot, physicsClientId=cid)
            else:
                st = p.getLinkState(robot, link, computeForwardKinematics=True, physicsClientId=cid)
                pos, orn = st[4], st[5]
            pos, orn = p.multiplyTransforms(pos, orn, lpos, lorn)
            T = np.eye(4)
            T[:3, :3] = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
            T[:3, 3] = pos
            if geom == p.GEOM_BOX:
                lo, hi = -np.array(dims) / 2, np.array(dims) / 2
            else:  # our OBJ boxes: bounds from the vertices
                v = np.array([list(map(float, ln.split()[1:4])) for ln in Path(fname.decode()).read_text().splitlines()
                              if ln.startswith("v ")])
                lo, hi = v.min(0), v.max(0)
            boxes.append((LINK_PARTS[link_names[link]], np.linalg.inv(T), lo, hi))
        return boxes
    finally:
        p.disconnect(cid)


def _backproject(depth_mm: np.ndarray, K: np.ndarray, T: np.ndarray, sel: np.ndarray) -> np.ndarray:
    v, u = np.nonzero(sel)
    z = depth_mm[v, u] / 1000.0
    x = (u - K[0, 2]) / K[0, 0] * z
    y = (v - K[1, 2]) / K[1, 1] * z
    pts = np.stack([x, y, z, np.ones_like(z)], 1)
    return (T @ pts.T).T[:, :3]


def _inside(points: np.ndarray, box, tol: float) -> np.ndarray:
    _, T_inv, lo, hi = box
    local = (T_inv[:3, :3] @ points.T).T + T_inv[:3, 3]
    return np.all((local >= lo - tol) & (local <= hi + tol), axis=1)


def test_masks_reproject_onto_robot_parts(tmp_path):
    from conftest import generate_dataset

    out = tmp_path / "d"
    # Paper geometry at a modest size, no noise: every robot pixel must land on its part.
    generate_dataset("--preset", "paper", "--out", str(out), "--episodes", "1", "--frames-per-episode", "12",
                 "--width", "160", "--height", "120", "--set", "world.n_objects=8")
    m = json.loads((out / "manifest.json").read_text())
    K = np.array(m["cameras"]["K"])
    names = [j["name"] for j in m["robot"]["joints"]]
    checked = {1: 0, 2: 0, 3: 0}
    for r in rows(out):
        mask, depth = decode(r["left_mask"]), decode(r["left_depth"])
        T = np.array(r["T_world_left"]).reshape(4, 4)
        boxes = _link_boxes(out, r["joints"], r["base_pose"], names)
        for k in (1, 2, 3):
            sel = (mask == k) & (depth > 0)
            if not sel.any():
                continue
            pts = _backproject(depth, K, T, sel)
            on_part = np.any([_inside(pts, b, 0.004) for b in boxes if b[0] == k], axis=0)
            assert on_part.mean() > 0.995, (k, on_part.mean())
            checked[k] += int(sel.sum())
        world = (mask == 0) & (depth > 0)
        pts = _backproject(depth, K, T, world)
        on_robot = np.any([_inside(pts, b, -0.004) for b in boxes], axis=0)
        assert on_robot.mean() < 0.001, on_robot.mean()
    assert checked[1] > 0 and checked[2] > 0, checked


def test_depth_agrees_with_stereo_shift(tiny_dataset):
    """At textured pixels, the best horizontal match between left and right is f*B/Z."""
    m = json.loads((tiny_dataset / "manifest.json").read_text())
    f, B = m["cameras"]["K"][0][0], m["cameras"]["baseline"]
    errors = []
    for r in rows(tiny_dataset)[:40]:
        left = cv2.cvtColor(decode(r["left_rgb"]), cv2.COLOR_BGR2GRAY).astype(np.float32)
        right = cv2.cvtColor(decode(r["right_rgb"]), cv2.COLOR_BGR2GRAY).astype(np.float32)
        depth = decode(r["left_depth"]) / 1000.0
        h, w = left.shape
        rad = 4
        for v in range(rad + 2, h - rad - 2, 6):
            for u in range(w // 2, w - rad - 2, 6):
                zpatch = depth[v - rad:v + rad + 1, u - rad - 1:u + rad + 2]
                if zpatch.min() <= 0 or zpatch.max() - zpatch.min() > 0.08 * zpatch.min():
                    continue  # depth edge or nothing there
                patch = left[v - rad:v + rad + 1, u - rad:u + rad + 1]
                if patch.std() < 6:
                    continue  # untextured: no reliable shift
                d_true = f * B / depth[v, u]
                best, cost = None, np.inf
                for d in range(0, min(u - rad, int(d_true) + 8)):
                    c = np.square(right[v - rad:v + rad + 1, u - d - rad:u - d + rad + 1] - patch).sum()
                    if c < cost:
                        best, cost = d, c
                if best is not None:
                    errors.append(best - d_true)
    errors = np.abs(np.array(errors))
    assert len(errors) > 30
    assert np.median(errors) < 0.6 and np.mean(errors < 1.5) > 0.85, (np.median(errors), np.mean(errors < 1.5))
