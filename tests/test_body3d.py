"""The fused 3-D body (bodyx_eval.dense.body3d) on a tiny real dataset: PyBullet's own
forward kinematics and depth, OpenCV stereo, open3d sampling and distances."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pybullet as p
import pytest

from bodyx_eval.dense.body3d import RigidBodyError, fuse_body, lift, vote, world_from_base
from test_dense import dense  # noqa: F401  (the tiny dataset's dense table: one fixture, not two)


@pytest.fixture(scope="module")
def body(dense):
    return fuse_body(dense, np.ones(dense.q, dtype=bool), frames=60, min_views=2)


def test_the_base_pose_is_placed_as_pybullet_places_the_base():
    cid = p.connect(p.DIRECT)
    try:
        for x, y, yaw in ((0.0, 0.0, 0.0), (0.4, -1.2, 2.5), (-0.3, 0.7, -1.0)):
            matrix = np.asarray(p.getMatrixFromQuaternion(p.getQuaternionFromEuler([0, 0, yaw]))).reshape(3, 3)
            T = world_from_base(np.array([x, y, yaw]))
            assert np.allclose(T[:3, :3], matrix, atol=1e-9) and np.allclose(T[:3, 3], [x, y, 0])
    finally:
        p.disconnect(cid)


def test_lift_inverts_the_pinhole_projection():
    K = np.array([[100.0, 0, 40], [0, 100.0, 30], [0, 0, 1]])
    depth = np.full((60, 80), 2.0)
    pixels = np.zeros((60, 80), dtype=bool)
    pixels[10, 70] = pixels[45, 5] = True
    T = world_from_base(np.array([1.0, 2.0, 0.3]))
    points = lift(depth, pixels, K, T)
    cam = (points - T[:3, 3]) @ T[:3, :3]            # back into the camera frame
    uv = cam[:, :2] / cam[:, 2:] * 100.0 + [40, 30]
    assert np.allclose(sorted(map(tuple, uv)), [(5, 45), (70, 10)], atol=1e-4)
    assert np.allclose(cam[:, 2], 2.0, atol=1e-5)


def test_the_vote_keeps_voxels_seen_by_enough_frames_at_their_mean():
    surface = np.array([[0.105, 0.205, 0.305]])
    frames = [surface + [[0.001 * k, 0, 0]] for k in range(3)] + [np.array([[5.0, 5.0, 5.0]])]
    colours = [np.full((1, 3), 10 * k, dtype=np.uint8) for k in range(4)]
    points, rgb = vote(frames, colours, voxel=0.01, min_views=3)
    assert points.shape == (1, 3)   # the point one frame alone put at (5, 5, 5) is voted out
    assert np.allclose(points[0], [0.106, 0.205, 0.305], atol=1e-6)
    assert rgb.tolist() == [[10, 10, 10]]
    assert len(vote(frames, colours, voxel=0.01, min_views=1)[0]) == 2


def test_true_masks_placed_with_the_simulators_depth_lie_on_the_true_robot(body):
    """The placement chain (pinhole, T_world_left, base_pose, URDF kinematics) is exact:
    only stereo and the masks may move a fused point off the robot. Both directions: the
    fused points lie on the sampled URDF surface, and the surface points the simulator's
    depth says were seen lie on the fused points."""
    placed = body.scores["truth-mask-simulator-depth"]
    assert placed["points"] > 50
    assert placed["accuracy"] < 0.01 and placed["precision_tau"] > 0.95
    assert placed["completeness"] < 0.01 and placed["recall_tau"] > 0.9
    assert body.seen.any() and (body.surface_part[body.seen] > 0).all()


def test_an_all_body_decision_fuses_the_world_too_and_scores_worse(body):
    """All-body decisions put the world's pixels in the cloud: far from the robot."""
    assert body.scores["predicted"]["points"] > body.scores["truth-mask"]["points"]
    assert body.scores["predicted"]["accuracy"] > body.scores["truth-mask"]["accuracy"]


def test_save_and_load_keep_everything(body, tmp_path):
    body.save(tmp_path / "b.npz")
    back = type(body).load(tmp_path / "b.npz")
    assert back.scores == body.scores and back.frames == body.frames
    assert np.array_equal(back.surface, body.surface) and np.array_equal(back.seen, body.seen)
    for source in body.clouds:
        assert np.array_equal(back.clouds[source], body.clouds[source])


def test_a_moving_arm_is_not_fused(tiny_dataset, dense, tmp_path):
    copy = tmp_path / "moving"
    shutil.copytree(tiny_dataset, copy)
    manifest = json.loads((copy / "manifest.json").read_text())
    manifest["config"]["robot"]["arm_moves"] = True
    (copy / "manifest.json").write_text(json.dumps(manifest))
    dense.dataset = str(copy)
    try:
        with pytest.raises(RigidBodyError, match="arm moves"):
            fuse_body(dense, np.ones(dense.q, dtype=bool))
    finally:
        dense.dataset = str(tiny_dataset)
