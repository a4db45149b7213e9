"""One PyBullet client holding the robot and one episode's world, rendering stereo frames.

A fresh client per episode: an episode's images then depend only on its own seed, never
on what a worker rendered before (determinism across worker counts and for resume).
"""
from __future__ import annotations

import contextlib
import os
import pkgutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from generate.bullet import p

from generate import camera
from generate.config import GeneratorConfig
from generate.meshes import box_obj
from generate.robot import JOINT_ORDER, LINK_PARTS, TEXTURED_LINKS
from generate.textures import world_texture, write_png
from generate.world import EpisodeWorld

SEG_FLAGS = p.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX


@contextlib.contextmanager
def quiet_stdout():
    """PyBullet's EGL plugin chatters from C on fds 1 and 2: silence both while it loads,
    so a CLI's stdout is its output and its stderr its one error line."""
    saved = os.dup(1), os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


def probe_egl() -> bool:
    """Can this machine load PyBullet's EGL renderer? (tried in a throw-away client)."""
    with quiet_stdout():
        cid = p.connect(p.DIRECT)
        try:
            egl = pkgutil.get_loader("eglRenderer")
            return egl is not None and p.loadPlugin(egl.get_filename(), "_eglRendererPlugin", physicsClientId=cid) >= 0
        finally:
            p.disconnect(cid)


@dataclass
class StereoFrame:
    left_rgb: np.ndarray  # HxWx3 uint8
    right_rgb: np.ndarray
    left_depth_mm: np.ndarray  # HxW uint16
    left_mask: np.ndarray  # HxW uint16 part ids
    right_mask: np.ndarray
    T_world_left: np.ndarray  # 4x4 OpenCV camera-to-world
    link_poses: dict[str, np.ndarray]


class Scene:
    """Robot + world in one PyBullet DIRECT client."""

    def __init__(self, cfg: GeneratorConfig, dataset_root: Path, renderer: str) -> None:
        self.cfg = cfg
        self.renderer = renderer
        with quiet_stdout():
            self.cid = p.connect(p.DIRECT)
            if renderer == "egl":
                egl = pkgutil.get_loader("eglRenderer")
                if egl is None or p.loadPlugin(egl.get_filename(), "_eglRendererPlugin", physicsClientId=self.cid) < 0:
                    raise RuntimeError("the EGL renderer plugin could not be loaded")
        self._tmp = tempfile.TemporaryDirectory(prefix="bodyx-scene-")
        self.K = camera.intrinsics(cfg.camera)
        cam = cfg.camera
        self.projection = p.computeProjectionMatrixFOV(cam.fov_y_deg, cam.width / cam.height, cam.near, cam.far,
                                                       physicsClientId=self.cid)
        # Textures first (PyBullet's EGL renderer shows the wrong image if a URDF texture came first).
        self._robot_textures = {
            kind: p.loadTexture(str(dataset_root / "textures" / f"robot_{kind}.png"), physicsClientId=self.cid)
            for kind in ("fine", "coarse")
        }
        self.robot = p.loadURDF(str(dataset_root / "robot.urdf"), useFixedBase=True,
                                flags=p.URDF_USE_MATERIAL_COLORS_FROM_MTL, physicsClientId=self.cid)
        self.link_index = {"base": -1}
        self.joint_index: dict[str, int] = {}
        for j in range(p.getNumJoints(self.robot, physicsClientId=self.cid)):
            info = p.getJointInfo(self.robot, j, physicsClientId=self.cid)
            self.link_index[info[12].decode()] = j
            if info[2] != p.JOINT_FIXED:
                self.joint_index[info[1].decode()] = j
        for link, kind in TEXTURED_LINKS.items():
            p.changeVisualShape(self.robot, self.link_index[link], textureUniqueId=self._robot_textures[kind],
                                rgbaColor=[1, 1, 1, 1], physicsClientId=self.cid)
        # Segmentation value -> part id lookup for the robot's links (+1: base is link -1).
        self._part_of_link = np.zeros(len(self.link_index) + 1, np.uint16)
        for name, idx in self.link_index.items():
            self._part_of_link[idx + 1] = LINK_PARTS[name]
        self.joint_names = list(self.joint_index)
        assert tuple(self.joint_names) == JOINT_ORDER, self.joint_names
        self.world_bodies: list[int] = []
        self.light = None

    # -- world -------------------------------------------------------------------------
    def build_world(self, world: EpisodeWorld, room_seed: int) -> None:
        """Create the room (textures from the dataset's world seed) and this episode's objects."""
        cfg = self.cfg.world
        lx, ly = cfg.room_size
        hz = cfg.room_height
        t = 0.1
        room_rng = np.random.default_rng(room_seed)
        slabs = [((lx, ly, t), (0, 0, -t / 2)), ((lx, ly, t), (0, 0, hz + t / 2)),
                 ((t, ly, hz), (lx / 2 + t / 2, 0, hz / 2)), ((t, ly, hz), (-lx / 2 - t / 2, 0, hz / 2)),
                 ((lx, t, hz), (0, ly / 2 + t / 2, hz / 2)), ((lx, t, hz), (0, -ly / 2 - t / 2, hz / 2))]
        for i, (size, pos) in enumerate(slabs):
            tex = self._texture(f"room{i}", world_texture(room_rng, 512))
            self._add_box(f"room{i}", size, pos, 0.0, tex, cfg.wall_texture_period)
        for i, obj in enumerate(world.objects):
            if obj.kind == "box":
                tex = self._texture(f"obj{i}", world_texture(np.random.default_rng(world.texture_seeds[obj.texture]), 256))
                self._add_box(f"obj{i}", obj.size, obj.position, obj.yaw, tex, period=max(obj.size) * 0.7)
            else:
                if obj.kind == "sphere":
                    vs = p.createVisualShape(p.GEOM_SPHERE, radius=obj.size[0], rgbaColor=obj.rgba, physicsClientId=self.cid)
                else:
                    vs = p.createVisualShape(p.GEOM_CYLINDER, radius=obj.size[0], length=obj.size[2],
                                             rgbaColor=obj.rgba, physicsClientId=self.cid)
                self.world_bodies.append(p.createMultiBody(0, -1, vs, obj.position,
                                                           p.getQuaternionFromEuler([0, 0, obj.yaw]),
                                                           physicsClientId=self.cid))
        x, y, yaw = world.base_pose
        p.resetBasePositionAndOrientation(self.robot, [x, y, 0], p.getQuaternionFromEuler([0, 0, yaw]),
                                          physicsClientId=self.cid)
        self.light = world.light

    def _texture(self, name: str, rgb: np.ndarray) -> int:
        path = os.path.join(self._tmp.name, f"{name}.png")
        write_png(path, rgb)
        return p.loadTexture(path, physicsClientId=self.cid)

    def _add_box(self, name: str, size, pos, yaw: float, tex: int, period: float) -> None:
        path = os.path.join(self._tmp.name, f"{name}.obj")
        with open(path, "w") as f:
            f.write(box_obj(size, period))
        vs = p.createVisualShape(p.GEOM_MESH, fileName=path, meshScale=[1, 1, 1], physicsClientId=self.cid)
        body = p.createMultiBody(0, -1, vs, pos, p.getQuaternionFromEuler([0, 0, yaw]), physicsClientId=self.cid)
        p.changeVisualShape(body, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1], physicsClientId=self.cid)
        self.world_bodies.append(body)

    # -- posture and rendering ---------------------------------------------------------
    def set_joints(self, values: dict[str, float]) -> None:
        for name, v in values.items():
            p.resetJointState(self.robot, self.joint_index[name], v, physicsClientId=self.cid)

    def link_pose(self, name: str) -> np.ndarray:
        """World pose (4x4) of a link frame."""
        idx = self.link_index[name]
        if idx == -1:
            pos, quat = p.getBasePositionAndOrientation(self.robot, physicsClientId=self.cid)
        else:
            st = p.getLinkState(self.robot, idx, computeForwardKinematics=True, physicsClientId=self.cid)
            pos, quat = st[4], st[5]
        T = np.eye(4)
        T[:3, :3] = np.asarray(p.getMatrixFromQuaternion(quat), float).reshape(3, 3)
        T[:3, 3] = pos
        return T

    def _render(self, T_cv: np.ndarray):
        cam, light = self.cfg.camera, self.light
        _, _, rgba, z, seg = p.getCameraImage(
            cam.width, cam.height, camera.gl_view_matrix(T_cv), self.projection,
            lightDirection=light.direction, lightColor=light.colour,
            lightAmbientCoeff=light.ambient, lightDiffuseCoeff=light.diffuse, lightSpecularCoeff=light.specular,
            shadow=0, flags=SEG_FLAGS,
            renderer=p.ER_BULLET_HARDWARE_OPENGL if self.renderer == "egl" else p.ER_TINY_RENDERER,
            physicsClientId=self.cid)
        rgb = np.asarray(rgba, np.uint8).reshape(cam.height, cam.width, 4)[:, :, :3]
        return np.ascontiguousarray(rgb), np.asarray(z, np.float32).reshape(cam.height, cam.width), \
            np.asarray(seg, np.int64).reshape(cam.height, cam.width)

    def _mask(self, seg: np.ndarray) -> np.ndarray:
        """Part id per pixel from PyBullet's segmentation (uid + ((link+1) << 24))."""
        uid = seg & 0xFFFFFF
        link = (seg >> 24) - 1
        mask = np.zeros(seg.shape, np.uint16)
        robot = (seg >= 0) & (uid == self.robot)
        mask[robot] = self._part_of_link[link[robot] + 1]
        return mask

    def render_stereo(self) -> StereoFrame:
        """Render both cameras at the current posture (the world must have been built)."""
        poses = {name: self.link_pose(name) for name in self.link_index}
        T_left = poses["left_camera"] @ _cv_frame()
        T_right = poses["right_camera"] @ _cv_frame()
        left_rgb, z, seg_l = self._render(T_left)
        right_rgb, _, seg_r = self._render(T_right)
        poses["left_camera"], poses["right_camera"] = T_left, T_right
        cam = self.cfg.camera
        return StereoFrame(left_rgb, right_rgb, camera.depth_mm(z, cam.near, cam.far),
                           self._mask(seg_l), self._mask(seg_r), T_left, poses)

    def close(self) -> None:
        with quiet_stdout():
            p.disconnect(self.cid)
        self._tmp.cleanup()


def _cv_frame() -> np.ndarray:
    """Camera link frame -> OpenCV optical frame (rotation only)."""
    T = np.eye(4)
    T[:3, :3] = camera.LINK_FROM_CV
    return T
