"""Scripted pick-and-place success rate with ground-truth boxes, and its cost.

Seeded random (src, dst) pairs in 6-8-object scenes (seed i, pair chosen as
`nametk sim pick-place` does), ground-truth boxes taken from the view where
the worse-seen of src and dst is seen best (`pickplace.best_view`; `--view`
forces one). The figure is the success rate (target >= 95%) with n, k and a
95% Wilson interval, plus median wall and CPU time per episode (rebuild,
render and the episode itself; scene sampling excluded), and how many
episodes needed a second grasp. Each `--seed-base`
is one run of `--pairs` consecutive seeds; all runs go into one JSON.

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
from toolkit.sim.pickplace_command import scene_for


def run_one(seed: int, view: str | None) -> dict[str, Any]:
    catalog = default_catalog()
    spec, src, dst = scene_for(seed, catalog, None, None)
    ids = spec.catalog_ids
    wall0, cpu0 = time.perf_counter(), time.process_time()
    try:
        _, outcome = run_scene_episode(spec, catalog, src_index=src, dst_index=dst, view=view)
    except NametkError as exc:  # src/dst not visible in the view: a failed episode, not a crash
        return {"seed": seed, "src": ids[src], "dst": ids[dst], "success": False, "reason": str(exc),
                "error": str(exc), "wall_s": time.perf_counter() - wall0,
                "cpu_s": time.process_time() - cpu0, "sim_s": 0.0}
    return {"seed": seed, "src": ids[src], "dst": ids[dst], "view": outcome.view, "success": outcome.success,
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
    n, k = len(rows), sum(r["success"] for r in rows)
    low, high = Rate(k, n).wilson95()
    return {
        "n": n,
        "k": k,
        "success_rate": k / n if n else 0.0,
        "wilson95": [low, high],
        "target": ">= 0.95",
        "view": view or "best of front/back/left/right (min over src, dst of visible_px x visible_fraction)",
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
    parser.add_argument("--view", default=None, help="force one view (default: the best view per episode)")
    args = parser.parse_args()
    runs = []
    with Progress() as progress:
        for base in args.seed_bases or [5000]:
            runs.append(run_seeds(base, args.pairs, args.view, progress))
    n, k = sum(r["n"] for r in runs), sum(r["k"] for r in runs)
    low, high = Rate(k, n).wilson95()
    result = {"n": n, "k": k, "success_rate": k / n if n else 0.0, "wilson95": [low, high],
              "target": ">= 0.95", "runs": runs}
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
            print(f"  failed seed {r['seed']}: {r['src']} -> {r['dst']}: {r['reason']} {r['error']}")
    print(f"all runs: {k}/{n} = {k / n:.1%} (95% Wilson [{low:.1%}, {high:.1%}]) -> {path}")


if __name__ == "__main__":
    main()
