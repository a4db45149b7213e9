"""Generator overhead per image codec: the full generator against bare PyBullet rendering of the same frames.

In one run: (1) `generate()` writes one episode of N stereo frames (worker process, world
building, noise, image encoding, Parquet writing, checksums, manifest), once per image
codec (`--image-codec`: png, raw-zstd); (2) a bare loop
builds the same scene in this process and only calls getCameraImage for the same left and
right views, discarding the images (its time includes building the scene, as the
generator's does). They alternate for `--repeats` rounds (the machines are noisy); prints
each round and, per codec, the median time ratio generator / bare rendering
(`generator_over_bare_time`, target <= 1.15) and generator time over the PNG generator's
in the same round (`generator_time_over_png`); above 1 means slower.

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
from bodyx.contract import IMAGE_CODECS, PNG_CODEC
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
    configs = {codec: build_config("paper", overrides={"episodes": 1, "frames_per_episode": args.frames,
                                                       "camera.width": args.width, "camera.height": args.height,
                                                       "image_codec": codec})
               for codec in IMAGE_CODECS}
    cfg = configs[PNG_CODEC]
    renderer = resolve_renderer(cfg.renderer)
    n = cfg.frames_per_episode
    print(f"renderer {renderer}, {n} stereo frames at {args.width}x{args.height}, {args.repeats} rounds, "
          f"codecs {', '.join(IMAGE_CODECS)}")
    generator_s: dict[str, list[float]] = {codec: [] for codec in IMAGE_CODECS}
    bytes_per_frame: dict[str, float] = {}
    bare_s = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):
            for codec, c in configs.items():
                out = Path(tmp) / f"bench{i}-{codec}"
                t0 = time.perf_counter()
                manifest = generate(c, out, workers=1, progress=False)
                generator_s[codec].append(time.perf_counter() - t0)
                bytes_per_frame[codec] = manifest["totals"]["bytes"] / manifest["totals"]["frames"]
            t_bare = bare_render(cfg, out, renderer)
            bare_s.append(t_bare)
            print(f"round {i}: bare rendering {t_bare:6.2f} s ({n / t_bare:5.1f} frames/s), " + ", ".join(
                f"{codec} {generator_s[codec][-1]:6.2f} s (x{generator_s[codec][-1] / t_bare:.2f})"
                for codec in IMAGE_CODECS))
    ratios = {codec: [g / b for g, b in zip(generator_s[codec], bare_s)] for codec in IMAGE_CODECS}
    over_png = {codec: [g / p for g, p in zip(generator_s[codec], generator_s[PNG_CODEC])] for codec in IMAGE_CODECS}
    medians = {codec: statistics.median(r) for codec, r in ratios.items()}
    for codec in IMAGE_CODECS:
        print(f"{codec:9s} median generator / bare rendering time = {medians[codec]:.2f}  (target <= 1.15); "
              f"generator time over PNG's x{statistics.median(over_png[codec]):.2f}; "
              f"{bytes_per_frame[codec] / 1e3:.1f} kB/frame")
    write_record(args.out, {"renderer": renderer, "frames": n, "width": args.width, "height": args.height,
                            "repeats": args.repeats, "bare_s": bare_s, "generator_s": generator_s,
                            "generator_over_bare_time": ratios, "median_generator_over_bare_time": medians,
                            "median_generator_time_over_png": {c: statistics.median(r) for c, r in over_png.items()},
                            "bytes_per_frame": bytes_per_frame})


if __name__ == "__main__":
    main()
