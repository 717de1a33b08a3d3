"""Rendering speed of the synthetic sequences (scene build + ray casting + PNG writing).

Usage: python benchmarks/bench_synth.py [--frames 300] [--presets drive sweep ...]
                                        [--effects] [--subrenders]
Prints one line per preset: wall and CPU seconds (CPU counts every thread), frames per second,
and the time a scene build alone takes (it is part of the total). Each preset renders at its own
default size (640x480; loop_drive 1241x376) unless --width/--height are given.

--effects: for each preset with a continuous path, also the time per frame of the view alone
(no effects) and with each imaging effect alone and all together, at frames spread over the
path (render + effect, no noise or PNG writing).
--subrenders: the motion blur by averaging full renders instead, at as many sub-renders as
the fast blur takes samples, for the comparison in the imaging module's docstring.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from pyvslam.datasets import synth
from pyvslam.datasets.synth import imaging
from pyvslam.datasets.synth.presets import get_preset
from pyvslam.datasets.synth.render import Renderer


def bench_render(args: argparse.Namespace, preset: str, tmp: str) -> None:
    t0 = time.perf_counter()
    synth.scene_for(preset, seed=0, frames=args.frames)
    build = time.perf_counter() - t0
    t0, c0 = time.perf_counter(), time.process_time()
    out = synth.render(
        Path(tmp) / preset, preset, frames=args.frames, width=args.width, height=args.height
    )
    total, cpu = time.perf_counter() - t0, time.process_time() - c0
    camera = synth.camera_for(args.width, args.height, preset)
    size = f"{camera.width}x{camera.height}"
    frames = len(list((out / "rgb").iterdir()))
    print(
        f"{preset:17s} {frames} frames {size}: {total:6.1f} s wall, {cpu:6.1f} s CPU "
        f"({frames / total:5.2f} frames/s; scene build {build:.1f} s)",
        flush=True,
    )


def bench_effects(args: argparse.Namespace, preset: str, samples: int = 4) -> None:
    spec = get_preset(preset)
    scene = synth.scene_for(preset)
    times = np.linspace(0.5, len(synth.trajectory_for(preset)) / spec.fps - 0.5, samples)
    cases = [("none", imaging.PLAIN)] + [(e, imaging.with_effects([e])) for e in imaging.EFFECTS]
    cases.append(("all", imaging.HANDHELD))
    for name, setting in cases:
        renderer = Renderer(scene, synth.camera_for(args.width, args.height, preset, setting))
        imaging.expose(renderer, spec.motion, float(times[0]), setting)  # warm caches
        t0, c0 = time.perf_counter(), time.process_time()
        for t in times:
            imaging.expose(renderer, spec.motion, float(t), setting)
        wall = (time.perf_counter() - t0) / samples
        cpu = (time.process_time() - c0) / samples
        print(
            f"{preset:17s} {name:16s} {wall:6.3f} s/frame wall ({1 / wall:5.2f} frames/s), "
            f"{cpu:6.3f} s CPU ({1 / cpu:5.2f} frames/s)",
            flush=True,
        )
        if name == "blur" and args.subrenders:
            bench_subrenders(renderer, spec, times, setting)


def bench_subrenders(renderer: Renderer, spec, times: np.ndarray, setting) -> None:
    """Blur as the mean of K full renders over the exposure, K = the fast blur's sample count."""
    counts, seconds = [], 0.0
    for t in times:
        half = setting.exposure_s / 2
        centre, start, end = (spec.motion(np.array([t + d])) for d in (0.0, -half, half))
        view = renderer.render(centre[0])
        first = imaging.image_motion(view, renderer, centre, start)
        step = imaging.image_motion(view, renderer, centre, end) - first
        k = int(np.clip(np.ceil(np.percentile(np.hypot(*step), 99)) + 1, 2, 25))
        counts.append(k)
        poses = spec.motion(t + (np.arange(k) + 0.5) / k * setting.exposure_s - half)
        c0 = time.process_time()
        np.mean([renderer.render(T).image for T in poses], axis=0)
        seconds += time.process_time() - c0
    per_frame = seconds / len(times)
    print(
        f"{spec.name:17s} {'blur subrenders':16s} {per_frame:6.3f} s CPU per frame "
        f"(mean {np.mean(counts):.1f} renders per frame)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--width", type=int, default=None)
    parser.add_argument("--height", type=int, default=None)
    parser.add_argument("--presets", nargs="+", default=list(synth.PRESETS))
    parser.add_argument("--effects", action="store_true", help="time each imaging effect")
    parser.add_argument("--subrenders", action="store_true", help="time blur by sub-renders")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for preset in args.presets:
            if args.effects:
                if get_preset(preset).motion is not None:
                    bench_effects(args, preset)
            else:
                bench_render(args, preset, tmp)


if __name__ == "__main__":
    main()
