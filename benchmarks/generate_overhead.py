"""Generator overhead: the full generator against bare PyBullet rendering of the same frames.

In one run: (1) `generate()` writes one episode of N stereo frames (worker process, world
building, noise, PNG encoding, Parquet writing, checksums, manifest); (2) a bare loop
builds the same scene in this process and only calls getCameraImage for the same left and
right views, discarding the images (its time includes building the scene, as the
generator's does). The two alternate for `--repeats` rounds (the
machines are noisy); prints each round and the median ratio (target <= 1.15).

    python benchmarks/generate_overhead.py [--frames 300] [--repeats 3] [--width 320 --height 240]

The record goes to reports/bench/generate_overhead.json.
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from generate import camera, seeds
from generate.bullet import p
from generate.config import build_config
from generate.robot import ARM_JOINTS, HEAD_JOINTS
from generate.run import generate, resolve_renderer
from generate.scene import SEG_FLAGS, Scene, _cv_frame
from generate.world import sample_world

from _record import default_out, write_record


def bare_render(cfg, root: Path, renderer: str) -> float:
    """Seconds to build the episode's scene and render its stereo frames, nothing else."""
    t0 = time.perf_counter()
    scene = Scene(cfg, root, renderer)
    rng = np.random.default_rng(seeds.episode_seed(cfg.seed, 0))
    world = sample_world(cfg, rng)
    rng.integers(0, 2**63)  # the generator draws its noise seed here: same postures follow
    scene.build_world(world, 0)
    scene.set_joints(dict(zip(ARM_JOINTS, cfg.robot.arm_posture)))
    cam, light = cfg.camera, world.light
    gl = p.ER_BULLET_HARDWARE_OPENGL if renderer == "egl" else p.ER_TINY_RENDERER
    for _ in range(cfg.frames_per_episode):
        scene.set_joints({HEAD_JOINTS[0]: rng.uniform(*cfg.robot.pan_range),
                          HEAD_JOINTS[1]: rng.uniform(*cfg.robot.tilt_range)})
        for link in ("left_camera", "right_camera"):
            view = camera.gl_view_matrix(scene.link_pose(link) @ _cv_frame())
            p.getCameraImage(cam.width, cam.height, view, scene.projection, lightDirection=light.direction,
                             lightColor=light.colour, lightAmbientCoeff=light.ambient,
                             lightDiffuseCoeff=light.diffuse, lightSpecularCoeff=light.specular, shadow=0,
                             flags=SEG_FLAGS, renderer=gl, physicsClientId=scene.cid)
    elapsed = time.perf_counter() - t0
    scene.close()
    return elapsed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--out", type=Path, default=default_out(__file__))
    args = ap.parse_args()
    cfg = build_config("paper", overrides={"episodes": 1, "frames_per_episode": args.frames,
                                           "camera.width": args.width, "camera.height": args.height})
    renderer = resolve_renderer(cfg.renderer)
    n = cfg.frames_per_episode
    print(f"renderer {renderer}, {n} stereo frames at {args.width}x{args.height}, {args.repeats} rounds")
    ratios, generator_s, bare_s = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):
            out = Path(tmp) / f"bench{i}"
            t0 = time.perf_counter()
            generate(cfg, out, workers=1, progress=False)
            t_gen = time.perf_counter() - t0
            t_bare = bare_render(cfg, out, renderer)
            ratios.append(t_gen / t_bare)
            generator_s.append(t_gen)
            bare_s.append(t_bare)
            print(f"round {i}: bare rendering {t_bare:6.2f} s ({n / t_bare:5.1f} frames/s), "
                  f"generator {t_gen:6.2f} s ({n / t_gen:5.1f} frames/s), ratio {ratios[-1]:.2f}")
    print(f"median ratio generator / bare rendering = {statistics.median(ratios):.2f}  (target <= 1.15)")
    write_record(args.out, {"renderer": renderer, "frames": n, "width": args.width, "height": args.height,
                            "repeats": args.repeats, "generator_s": generator_s, "bare_s": bare_s,
                            "ratios": ratios, "median_ratio_generator_bare": statistics.median(ratios)})


if __name__ == "__main__":
    main()
