"""Scripted pick-and-place success rate with ground-truth boxes, and its cost.

Seeded pairs drawn the way the eval set draws them: a 6-8-object scene of
seed i holding a wide destination (`eval_set.wide_destination`), a view
chosen among those where objects are seen, and the (src, dst) pair the
instruction generator would choose there (`InstructionGenerator.choose_pair`:
a destination the source fits, or at the stress share an awkward one,
reported apart). Ground-truth boxes come from that view (`--view best`: the
view where the worse-seen of src and dst is seen best, `pickplace.best_view`).
The figure is the success rate over fitting destinations (target >= 95%)
with n, k and a 95% Wilson interval, plus median wall and CPU time per
episode (rebuild, render and the episode itself; scene sampling excluded),
and how many episodes needed a second grasp. Each `--seed-base` is one run
of `--pairs` consecutive seeds; all runs go into one JSON.

    python -m bench.bench_pick_place --pairs 50 --seed-base 5000 --seed-base 7000
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

from rich.progress import Progress

import toolkit.sim  # noqa: F401  (selects MUJOCO_GL before mujoco loads)
from bench.machine import write_result
from toolkit.errors import NametkError
from toolkit.evaluate.statistics import Rate
from toolkit.sim.catalog import default_catalog
from toolkit.sim.pickplace import run_scene_episode


def eval_like_pair(seed: int) -> tuple[Any, int, int, str, str]:
    """(scene spec, src, dst, view, placement) of seed as the eval set would draw them."""
    import numpy as np

    from toolkit.dataset.eval_set import EvalSetConfig, wide_destination
    from toolkit.dataset.language_step import build_generator, usable_views, view_contexts
    from toolkit.sim.render import SceneRenderer
    from toolkit.sim.scene import EVAL_OBJECT_RANGE, rebuild, sample_scene

    catalog = default_catalog()
    wide = wide_destination(catalog, seed, 0)
    spec = sample_scene(seed, catalog, object_range=EVAL_OBJECT_RANGE, include=(wide,))
    with SceneRenderer(rebuild(spec, catalog), amodal=True) as renderer:
        frames = renderer.render_views()
    visible = EvalSetConfig().min_visible_fraction
    contexts = view_contexts(spec, frames, scene_id=f"s{seed}", min_visible_fraction=visible)
    rng = np.random.default_rng([seed, 1])
    views = usable_views(contexts)
    view = views[int(rng.integers(len(views)))]
    generator = build_generator(catalog, (("split", "eval"),))
    src, dst = generator.choose_pair(contexts[view], rng)
    placement = generator.supports.placement(spec.catalog_ids[src], spec.catalog_ids[dst]) or "awkward"
    return spec, src, dst, view, placement


def run_one(seed: int, view: str | None) -> dict[str, Any]:
    catalog = default_catalog()
    spec, src, dst, paired_view, placement = eval_like_pair(seed)
    view = None if view == "best" else view or paired_view
    ids = spec.catalog_ids
    wall0, cpu0 = time.perf_counter(), time.process_time()
    try:
        _, outcome = run_scene_episode(spec, catalog, src_index=src, dst_index=dst, view=view)
    except NametkError as exc:  # src/dst not visible in the view: a failed episode, not a crash
        return {"seed": seed, "src": ids[src], "dst": ids[dst], "placement": placement,
                "success": False, "reason": str(exc),
                "error": str(exc), "wall_s": time.perf_counter() - wall0,
                "cpu_s": time.process_time() - cpu0, "sim_s": 0.0}
    return {"seed": seed, "src": ids[src], "dst": ids[dst], "placement": placement, "view": outcome.view,
            "success": outcome.success,
            "reason": outcome.reason, "error": outcome.error, "held_right_object": outcome.held_index == src,
            "pick_attempts": outcome.pick_attempts,
            "wall_s": time.perf_counter() - wall0, "cpu_s": time.process_time() - cpu0,
            "episode_wall_s": outcome.wall_s, "sim_s": outcome.sim_s}


def run_seeds(first_seed: int, pairs: int, view: str | None, progress: Progress) -> dict[str, Any]:
    """One run: `pairs` episodes on seeds first_seed ... first_seed + pairs - 1, summarised."""
    rows = []
    task = progress.add_task(f"pick-and-place seeds {first_seed}+", total=pairs)
    for i in range(pairs):
        rows.append(run_one(first_seed + i, view))
        progress.advance(task)
    fitting = [r for r in rows if r["placement"] != "awkward"]
    n, k = len(fitting), sum(r["success"] for r in fitting)
    low, high = Rate(k, n).wilson95()
    return {
        "n": n,
        "k": k,
        "success_rate": k / n if n else 0.0,
        "wilson95": [low, high],
        "target": ">= 0.95 over destinations the source fits",
        "stress_share": Rate.of(r["success"] for r in rows if r["placement"] == "awkward").to_dict(),
        "view": {None: "the view the eval set would pair (random among views that show objects)",
                 "best": "best of front/back/left/right (min over src, dst of visible_px x visible_fraction)",
                 }.get(view, view),
        "seeds": [first_seed, first_seed + pairs - 1],
        "median_wall_s_per_episode": statistics.median(r["wall_s"] for r in rows),
        "median_cpu_s_per_episode": statistics.median(r["cpu_s"] for r in rows),
        "median_sim_s_per_episode": statistics.median(r["sim_s"] for r in rows),
        "retried_episodes": sum(r.get("pick_attempts", 1) > 1 for r in rows),
        "failures": [r for r in rows if not r["success"]],
        "episodes": rows,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=50, help="number of seeded (src, dst) pairs per run")
    parser.add_argument("--seed-base", type=int, action="append", dest="seed_bases",
                        help="first seed of a run (repeat for several runs; default 5000)")
    parser.add_argument("--view", default=None,
                        help="force one view, or 'best' (default: the view the eval set would pair)")
    args = parser.parse_args()
    runs = []
    with Progress() as progress:
        for base in args.seed_bases or [5000]:
            runs.append(run_seeds(base, args.pairs, args.view, progress))
    n, k = sum(r["n"] for r in runs), sum(r["k"] for r in runs)
    low, high = Rate(k, n).wilson95()
    stress = Rate(sum(r["stress_share"]["k"] for r in runs), sum(r["stress_share"]["n"] for r in runs))
    result = {"n": n, "k": k, "success_rate": k / n if n else 0.0, "wilson95": [low, high],
              "target": ">= 0.95 over destinations the source fits", "stress_share": stress.to_dict(),
              "pairs": "drawn as the eval set draws them (bench_pick_place.eval_like_pair)", "runs": runs}
    path = write_result("pick_place", result, "gymnasium-robotics")
    for run in runs:
        rn, rk = run["n"], run["k"]
        rlow, rhigh = run["wilson95"]
        print(f"seeds {run['seeds'][0]}-{run['seeds'][1]}: success {rk}/{rn} = {rk / rn:.1%} "
              f"(95% Wilson [{rlow:.1%}, {rhigh:.1%}]; target >= 95%)")
        print(f"  median per episode: {run['median_wall_s_per_episode']:.2f} s wall, "
              f"{run['median_cpu_s_per_episode']:.2f} s CPU, "
              f"{run['median_sim_s_per_episode']:.1f} s simulated; "
              f"{run['retried_episodes']} episodes re-grasped")
        for r in run["failures"]:
            print(f"  failed seed {r['seed']} [{r['placement']}]: {r['src']} -> {r['dst']}: {r['reason']} "
                  f"{r['error']}")
    print(f"all runs, fitting destinations: {k}/{n} = {k / n:.1%} (95% Wilson [{low:.1%}, {high:.1%}]); "
          f"stress share {stress} -> {path}")


if __name__ == "__main__":
    main()
