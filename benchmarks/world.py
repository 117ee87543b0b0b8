"""Speed of the simulated world: scene building, physics and rendering.

Run: ``MUJOCO_GL=egl LP_NUM_THREADS=1 .venv/bin/python benchmarks/world.py``

Measures, as medians over repetitions in one run (shared machines are noisy):

* building a scene's model: bila's MjSpec builder vs. the same model built
  element by element with ``dm_control.mjcf`` (the XML is parsed before timing,
  so both sides pay for creating the same elements and compiling them);
* physics steps per second of a crowded scene (12 obstacles on a desk);
* render time of one 224x224 RGB-D frame and of one segmentation frame;
* the cost of a renderer per scene: ``mujoco.Renderer`` (a GL context each)
  against bila's renderer (one GL context per process).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
import xml.etree.ElementTree as ET

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from dm_control import mjcf  # noqa: E402

from bila_sim.world.render import Renderer  # noqa: E402
from bila_sim.world.scene import SceneOptions, sample_scene  # noqa: E402


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def build_with_mjcf(tree: ET.Element, assets: dict[str, bytes]) -> mujoco.MjModel:
    """Create every element of ``tree`` through the dm_control.mjcf API, then compile."""
    root = mjcf.RootElement(model=tree.get("model"))

    def copy(src: ET.Element, dst) -> None:
        for child in src:
            attrs = dict(child.attrib)
            if "file" in attrs:
                name = attrs.pop("file")
                attrs["file"] = mjcf.Asset(assets[name], os.path.splitext(name)[1])
            if child.tag == "freejoint":
                node = dst.add("freejoint", **attrs)
            else:
                node = _find_or_add(dst, child.tag, attrs)
            copy(child, node)

    copy(tree, root)
    return mjcf.Physics.from_mjcf_model(root).model.ptr


_SINGLETONS = {"compiler", "option", "visual", "statistic", "size", "default", "asset", "worldbody",
               "equality", "contact", "global", "quality", "headlight", "map"}


def _find_or_add(parent, tag: str, attrs: dict):
    if tag in _SINGLETONS and hasattr(parent, tag):
        node = getattr(parent, tag)
        for key, value in attrs.items():
            setattr(node, key, value)
        return node
    return parent.add(tag, **attrs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    rng_seed = 123
    options = SceneOptions(destination="desk", n_obstacles=8, settle_seconds=0.0)

    def mjspec_build():
        sample_scene(np.random.default_rng(rng_seed), options)

    scene = sample_scene(np.random.default_rng(rng_seed), options)
    # mjcf reserves '/' for scoping: rename every identifier (and asset key) alike.
    tree = ET.fromstring(scene.spec.to_xml())
    for element in tree.iter():
        element.attrib.update({k: v.replace("/", "_") for k, v in element.attrib.items()})
    assets = {key.replace("/", "_"): value for key, value in scene.spec.assets.items()}
    t_spec = median_time(mjspec_build, args.repeats)
    try:
        t_mjcf = median_time(lambda: build_with_mjcf(tree, assets), args.repeats)
    except Exception as error:  # report, do not hide, a translation failure
        t_mjcf = float("nan")
        print(f"mjcf build failed: {error}")

    crowded = sample_scene(np.random.default_rng(7), SceneOptions(destination="desk", n_obstacles=12))
    steps = 500
    t_steps = median_time(lambda: crowded.step(steps), args.repeats)

    renderer = crowded.renderer
    renderer.rgbd(crowded.data, "head")
    t_rgbd = median_time(lambda: renderer.rgbd(crowded.data, "head"), 5 * args.repeats)
    t_seg = median_time(lambda: renderer.segmentation(crowded.data, "head"), 5 * args.repeats)

    def ours():
        Renderer(crowded.model, 224, 224).close()

    def theirs():
        mujoco.Renderer(crowded.model, 224, 224).close()

    t_ours = median_time(ours, args.repeats)
    t_theirs = median_time(theirs, args.repeats)

    print(f"scene build + compile (8 obstacles): MjSpec {1e3 * t_spec:.1f} ms, "
          f"dm_control.mjcf {1e3 * t_mjcf:.1f} ms ({t_mjcf / t_spec:.1f}x)")
    print(f"physics, crowded desk (12 obstacles, {crowded.model.ngeom} geoms): "
          f"{steps / t_steps:,.0f} steps/s ({steps / t_steps * crowded.model.opt.timestep:.1f}x real time)")
    print(f"render 224x224: RGB-D {1e3 * t_rgbd:.1f} ms/frame, segmentation {1e3 * t_seg:.1f} ms/frame")
    print(f"renderer per scene: bila (shared GL context) {1e3 * t_ours:.1f} ms, "
          f"mujoco.Renderer {1e3 * t_theirs:.1f} ms")


if __name__ == "__main__":
    main()
