"""Scene render throughput: the toolkit's SceneRenderer vs a bare mujoco.Renderer loop.

Both do the same work on the same compiled models and settings: for each of
the 4 views, RGB + depth + segmentation at 640x480. The toolkit additionally
turns the outputs into typed frames (background masking, instance labels,
boxes). Runs alternate A/B per scene so load swings hit both alike; the
ratio of median times is the figure (target >= 0.9). The amodal
visible-fraction pass (extra low-resolution renders) is timed separately.

    python -m bench.bench_render --scenes 12
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable, Sequence

import toolkit.sim  # noqa: F401  (selects MUJOCO_GL before mujoco loads)

import mujoco  # isort: skip

from bench.machine import write_result
from toolkit.sim.catalog import default_catalog
from toolkit.sim.render import SceneRenderer
from toolkit.sim.scene import EVAL_OBJECT_RANGE, rebuild, sample_scene
from toolkit.sim.world import World


def bare_loop(
    world: World, *, views: Sequence[str] | None = None, width: int = 640, height: int = 480
) -> None:
    """RGB + depth + segmentation of each view with a plain mujoco.Renderer (the baseline)."""
    renderer = mujoco.Renderer(world.model, height, width)
    try:
        for view in views if views is not None else [c.name for c in world.cameras]:
            renderer.update_scene(world.data, camera=view)
            renderer.render()
            renderer.enable_depth_rendering()
            renderer.render()
            renderer.disable_depth_rendering()
            renderer.enable_segmentation_rendering()
            renderer.render()
            renderer.disable_segmentation_rendering()
    finally:
        renderer.close()


def toolkit_loop(world: World, *, amodal: bool) -> None:
    with SceneRenderer(world, amodal=amodal) as renderer:
        renderer.render_views()


def timed(fn: Callable[[], None]) -> tuple[float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - wall, time.process_time() - cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=12)
    args = parser.parse_args()
    catalog = default_catalog()
    worlds = [
        rebuild(sample_scene(1000 + i, catalog, object_range=EVAL_OBJECT_RANGE), catalog)
        for i in range(args.scenes)
    ]
    bare_loop(worlds[0])  # warm up GL and caches for both
    toolkit_loop(worlds[0], amodal=False)
    times: dict[str, list[float]] = {"bare": [], "toolkit": [], "toolkit_amodal": []}
    for world in worlds:
        times["bare"].append(timed(lambda w=world: bare_loop(w))[0])
        times["toolkit"].append(timed(lambda w=world: toolkit_loop(w, amodal=False))[0])
        times["toolkit_amodal"].append(timed(lambda w=world: toolkit_loop(w, amodal=True))[0])
    med = {k: statistics.median(v) for k, v in times.items()}
    result = {
        "scenes": args.scenes,
        "views_per_scene": 4,
        "resolution": [640, 480],
        "median_s_per_scene": med,
        "scenes_per_s": {k: 1 / v for k, v in med.items()},
        "throughput_ratio_toolkit_vs_bare": med["bare"] / med["toolkit"],
        "throughput_ratio_with_amodal_vs_bare": med["bare"] / med["toolkit_amodal"],
        "target": ">= 0.9 (toolkit vs bare, same work)",
    }
    path = write_result("render", result)
    print(
        f"median s/scene (4 views): bare {med['bare']:.3f}  toolkit {med['toolkit']:.3f}  "
        f"toolkit+amodal {med['toolkit_amodal']:.3f}"
    )
    print(
        f"throughput ratio toolkit/bare: {result['throughput_ratio_toolkit_vs_bare']:.3f} "
        f"(with amodal pass: {result['throughput_ratio_with_amodal_vs_bare']:.3f}) -> {path}"
    )


if __name__ == "__main__":
    main()
