"""The dataset's static assets: robot.urdf, its meshes and the seeded robot textures.

Texture sizes are configured in image pixels at each textured part's nominal viewing
distance (head to part, with the held arm posture), because what matters for the paper's
claims is how big a dot or block looks to the camera. This module converts them into a
texture tile's physical size, which the meshes' UVs then use.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from generate.bullet import p

from generate import camera
from generate.config import GeneratorConfig
from generate.robot import ARM_JOINTS, TEXTURED_LINKS, RobotFiles, write_robot
from generate.textures import coarse_texture, fine_texture, write_png

FINE_TEXELS = 4  # texels per fine dot
COARSE_BLOCKS_PER_TILE = 8


def _part_distances(root: Path, cfg: GeneratorConfig) -> dict[str, float]:
    """Head-to-link-centre distance for each textured link, in the held arm posture."""
    cid = p.connect(p.DIRECT)
    try:
        robot = p.loadURDF(str(root / "robot.urdf"), useFixedBase=True, physicsClientId=cid)
        names = {}
        for j in range(p.getNumJoints(robot, physicsClientId=cid)):
            info = p.getJointInfo(robot, j, physicsClientId=cid)
            names[info[12].decode()] = j
            if info[1].decode() in ARM_JOINTS:
                p.resetJointState(robot, j, cfg.robot.arm_posture[ARM_JOINTS.index(info[1].decode())],
                                  physicsClientId=cid)
        head = np.array(p.getLinkState(robot, names["head_tilt_link"], computeForwardKinematics=True,
                                       physicsClientId=cid)[4])
        out = {}
        for link in TEXTURED_LINKS:
            # the link frame sits at the joint; its box extends along +x: use the AABB centre
            lo, hi = p.getAABB(robot, names[link], physicsClientId=cid)
            out[link] = float(np.linalg.norm((np.array(lo) + np.array(hi)) / 2 - head))
        return out
    finally:
        p.disconnect(cid)


def write_assets(cfg: GeneratorConfig, root: Path, robot_seed: np.random.SeedSequence) -> tuple[RobotFiles, dict]:
    """Write robot.urdf, meshes/ and textures/ into `root`; return the files and texture facts."""
    write_robot(cfg, root, {link: 1.0 for link in TEXTURED_LINKS})  # kinematics only
    dist = _part_distances(root, cfg)
    f = float(camera.intrinsics(cfg.camera)[1, 1])
    t = cfg.texture
    fine_d = dist["forearm"]
    coarse_d = dist["upper_arm"]
    fine_element_m = t.fine_element_px * fine_d / f
    coarse_block_m = t.coarse_block_px * coarse_d / f
    periods = {
        "upper_arm": coarse_block_m * COARSE_BLOCKS_PER_TILE,
        "forearm": fine_element_m * t.resolution / FINE_TEXELS,
        "hand": fine_element_m * t.resolution / FINE_TEXELS,
    }
    files = write_robot(cfg, root, periods)
    fine_rng, coarse_rng = (np.random.default_rng(s) for s in robot_seed.spawn(2))
    tex_dir = root / "textures"
    tex_dir.mkdir(exist_ok=True)
    write_png(str(tex_dir / "robot_fine.png"), fine_texture(fine_rng, t.resolution, FINE_TEXELS, t.saturation))
    write_png(str(tex_dir / "robot_coarse.png"),
              coarse_texture(coarse_rng, t.resolution, t.resolution // COARSE_BLOCKS_PER_TILE, t.saturation))
    facts = {
        "fine": {"file": "textures/robot_fine.png", "element_px": t.fine_element_px,
                 "element_m": fine_element_m, "nominal_distance_m": fine_d},
        "coarse": {"file": "textures/robot_coarse.png", "block_px": t.coarse_block_px,
                   "block_m": coarse_block_m, "nominal_distance_m": coarse_d},
    }
    return files, facts

