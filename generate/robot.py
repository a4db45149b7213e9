"""The paper's test-bed robot as a URDF written from parameters.

A mobile base; a mast with a pan/tilt camera head carrying two parallel cameras; a 4-DoF
arm on a pedestal, held in front of the head so that the head sees it for part of its
range. The arm's upper link carries the *coarse* texture, its forearm and hand the *fine*
one. Every link belongs to one ground-truth part (manifest `robot.parts`).
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path


from generate.config import GeneratorConfig
from generate.meshes import box_obj

# Ground-truth part ids (mask values). 0 is the world.
PART_FINE, PART_COARSE, PART_REST = 1, 2, 3
PARTS = {
    PART_FINE: {"name": "forearm_fine", "texture": "fine"},
    PART_COARSE: {"name": "upper_arm_coarse", "texture": "coarse"},
    PART_REST: {"name": "rest_of_robot", "texture": "plain"},
}

# Geometry (m). Chosen so that, with the default head ranges, the body fills the image
# centre for roughly a quarter of head postures (measured in the dataset summary).
BASE_SIZE = (0.6, 0.45, 0.3)
MAST_X = -0.15
SHOULDER_XYZ = (0.16, -0.2, 0.62)
UPPER_ARM = (0.30, 0.13, 0.13)  # length, width, height
FOREARM = (0.55, 0.15, 0.15)
HAND = (0.12, 0.12, 0.07)
CAMERA_FORWARD = 0.03  # optical centres in front of the tilt axis

# Link name -> part id. The base link (PyBullet index -1) is "base".
LINK_PARTS = {
    "base": PART_REST,
    "head_pan_link": PART_REST,
    "head_tilt_link": PART_REST,
    "left_camera": PART_REST,
    "right_camera": PART_REST,
    "shoulder_link": PART_REST,
    "upper_arm": PART_COARSE,
    "forearm": PART_FINE,
    "hand": PART_FINE,
}
TEXTURED_LINKS = {"upper_arm": "coarse", "forearm": "fine", "hand": "fine"}
HEAD_JOINTS = ("head_pan", "head_tilt")
ARM_JOINTS = ("arm_shoulder_yaw", "arm_shoulder_pitch", "arm_elbow", "arm_wrist")
JOINT_ORDER = HEAD_JOINTS + ARM_JOINTS  # movable joints in URDF order = the `joints` column order


@dataclass
class RobotFiles:
    urdf_text: str
    sha256: str


def _visual(mesh: str | None, size, xyz=(0, 0, 0), rgba=(0.55, 0.55, 0.58, 1)) -> str:
    geom = (f'<mesh filename="{mesh}" scale="1 1 1"/>' if mesh
            else f'<box size="{size[0]:.4f} {size[1]:.4f} {size[2]:.4f}"/>')
    origin = f'<origin xyz="{xyz[0]:.4f} {xyz[1]:.4f} {xyz[2]:.4f}" rpy="0 0 0"/>'
    colour = " ".join(f"{c:.3f}" for c in rgba)
    return (f"<visual>{origin}<geometry>{geom}</geometry>"
            f'<material name="rgba {colour}"><color rgba="{colour}"/></material></visual>')


def _link(name: str, visuals: list[str]) -> str:
    inertial = ('<inertial><mass value="1.0"/><origin xyz="0 0 0"/>'
                '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>')
    return f'<link name="{name}">{inertial}{"".join(visuals)}</link>'


def _joint(name: str, kind: str, parent: str, child: str, xyz, axis=(0, 0, 1), limits=None) -> str:
    lim = ""
    if limits is not None:
        lim = f'<limit lower="{limits[0]:.4f}" upper="{limits[1]:.4f}" effort="10" velocity="2"/>'
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz[0]:.4f} {xyz[1]:.4f} {xyz[2]:.4f}" rpy="0 0 0"/>'
            f'<axis xyz="{axis[0]} {axis[1]} {axis[2]}"/>{lim}</joint>')


def arm_limits(cfg: GeneratorConfig) -> list[tuple[float, float]]:
    """Arm joint limits: the held posture, or a band around it when the arm moves."""
    r = cfg.robot
    half = r.arm_range if r.arm_moves else 0.0
    return [(a - half, a + half) for a in r.arm_posture]


def write_robot(cfg: GeneratorConfig, root: Path, uv_periods: dict[str, float]) -> RobotFiles:
    """Write `robot.urdf` and its meshes into the dataset directory `root`.

    `uv_periods` gives, per textured link, the physical size (m) of one texture tile; it is
    what turns texture sizes in texels into sizes in the image.
    """
    mesh_dir = root / "meshes"
    mesh_dir.mkdir(parents=True, exist_ok=True)

    def mesh(name: str, size, centre) -> str:
        rel = f"meshes/{name}.obj"
        (root / rel).write_text(box_obj(size, uv_periods[name], centre))
        return rel

    r, cam = cfg.robot, cfg.camera
    h = r.head_height
    bx, by, bz = BASE_SIZE
    sx, sy, sz = SHOULDER_XYZ
    grey, dark = (0.55, 0.55, 0.58, 1), (0.25, 0.25, 0.28, 1)
    links = [
        _link("base", [
            _visual(None, BASE_SIZE, (0, 0, bz / 2), grey),
            _visual(None, (0.06, 0.06, h - bz - 0.06), (MAST_X, 0, bz + (h - bz - 0.06) / 2), dark),
            _visual(None, (0.09, 0.09, sz - bz), (sx, sy, bz + (sz - bz) / 2), dark),
        ]),
        _link("head_pan_link", [_visual(None, (0.08, 0.1, 0.04), (0, 0, -0.04), dark)]),
        _link("head_tilt_link", [_visual(None, (0.04, cam.baseline + 0.08, 0.05), (-0.04, 0, 0), grey)]),
        _link("left_camera", []),
        _link("right_camera", []),
        _link("shoulder_link", [_visual(None, (0.1, 0.1, 0.08), (0, 0, 0.04), dark)]),
        _link("upper_arm", [_visual(mesh("upper_arm", UPPER_ARM, (UPPER_ARM[0] / 2, 0, 0)), UPPER_ARM, rgba=(1, 1, 1, 1))]),
        _link("forearm", [_visual(mesh("forearm", FOREARM, (FOREARM[0] / 2, 0, 0)), FOREARM, rgba=(1, 1, 1, 1))]),
        _link("hand", [_visual(mesh("hand", HAND, (HAND[0] / 2, 0, 0)), HAND, rgba=(1, 1, 1, 1))]),
    ]
    lims = arm_limits(cfg)
    joints = [
        _joint("head_pan", "revolute", "base", "head_pan_link", (MAST_X, 0, h), (0, 0, 1), r.pan_range),
        _joint("head_tilt", "revolute", "head_pan_link", "head_tilt_link", (0, 0, 0), (0, 1, 0), r.tilt_range),
        _joint("left_camera_mount", "fixed", "head_tilt_link", "left_camera", (CAMERA_FORWARD, cam.baseline / 2, 0)),
        _joint("right_camera_mount", "fixed", "head_tilt_link", "right_camera", (CAMERA_FORWARD, -cam.baseline / 2, 0)),
        _joint("arm_shoulder_yaw", "revolute", "base", "shoulder_link", (sx, sy, sz), (0, 0, 1), lims[0]),
        _joint("arm_shoulder_pitch", "revolute", "shoulder_link", "upper_arm", (0, 0, 0.08), (0, 1, 0), lims[1]),
        _joint("arm_elbow", "revolute", "upper_arm", "forearm", (UPPER_ARM[0], 0, 0), (0, 1, 0), lims[2]),
        _joint("arm_wrist", "revolute", "forearm", "hand", (FOREARM[0], 0, 0), (1, 0, 0), lims[3]),
    ]
    text = ('<?xml version="1.0"?>\n<robot name="bodyx_paper_testbed">\n  '
            + "\n  ".join(links + joints) + "\n</robot>\n")
    path = root / "robot.urdf"
    path.write_text(text)
    return RobotFiles(text, hashlib.sha256(text.encode()).hexdigest())


def link_parents() -> dict[str, str]:
    """Transform tree of the named frames (for formats that carry one)."""
    return {"base": "world", "head_pan_link": "base", "head_tilt_link": "head_pan_link",
            "left_camera": "head_tilt_link", "right_camera": "head_tilt_link",
            "shoulder_link": "base", "upper_arm": "shoulder_link", "forearm": "upper_arm", "hand": "forearm"}

