"""Island sleeping side by side: the same pick-and-place episodes with bodies at rest asleep and awake.

`SimRobot` turns on MuJoCo's island sleeping (`MotionConfig.sleep`, the default): objects that stand
still cost no physics until something awake touches them. This runs each seeded pair of
`bench_pick_place` (ground-truth boxes, the view the eval set would pair) twice in one process, with
`sleep=True` and `sleep=False`, the order alternating from seed to seed, and reports the paired CPU
ratio (episode only: rebuild, render, skills and physics), how many verdicts agree, and each one that
does not. The ceiling benchmark (`--baseline`) compares the two over 582 episodes of the eval protocol.

    python -m bench.bench_sleep --pairs 40 --seed-base 5000
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

import toolkit.sim  # noqa: F401  (selects MUJOCO_GL before mujoco loads)
from bench.bench_pick_place import eval_like_pair
from bench.machine import write_result
from toolkit.errors import NametkError
from toolkit.evaluate.statistics import Rate
from toolkit.progress import progress_bar
from toolkit.sim.catalog import default_catalog
from toolkit.sim.pickplace import EpisodeConfig, run_scene_episode
from toolkit.sim.robot import MotionConfig


def episode(seed: int, sleep: bool) -> dict[str, Any]:
    """One seeded pair's episode with sleeping on or off: verdict, CPU and simulated seconds."""
    spec, src, dst, view, placement = eval_like_pair(seed)
    cpu0 = time.process_time()
    try:
        _, outcome = run_scene_episode(spec, default_catalog(), src_index=src, dst_index=dst, view=view,
                                       config=EpisodeConfig(motion=MotionConfig(sleep=sleep)))
        success, reason, sim_s = outcome.success, outcome.reason, outcome.sim_s
    except NametkError as exc:  # src or dst not seen in the view: the same for both settings
        success, reason, sim_s = False, str(exc), 0.0
    return {"seed": seed, "placement": placement, "success": success, "reason": reason,
            "cpu_s": time.process_time() - cpu0, "sim_s": sim_s}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=40, help="seeded pairs, each run asleep and awake")
    parser.add_argument("--seed-base", type=int, default=5000, help="first seed (as bench_pick_place)")
    args = parser.parse_args()
    rows: list[dict[str, Any]] = []
    with progress_bar() as bar:
        task = bar.add_task("episodes, asleep and awake", total=args.pairs)
        for seed in range(args.seed_base, args.seed_base + args.pairs):
            order = (True, False) if seed % 2 == 0 else (False, True)
            runs = {sleep: episode(seed, sleep) for sleep in order}
            rows.append({"seed": seed, "asleep": runs[True], "awake": runs[False]})
            bar.advance(task)
    timed = [r for r in rows if r["awake"]["sim_s"] > 0]
    ratios = [r["asleep"]["cpu_s"] / r["awake"]["cpu_s"] for r in timed]
    result = {
        "pairs": args.pairs,
        "seed_base": args.seed_base,
        "same_verdict": Rate.of(r["asleep"]["success"] == r["awake"]["success"] for r in rows).to_dict(),
        "success_asleep": Rate.of(r["asleep"]["success"] for r in rows).to_dict(),
        "success_awake": Rate.of(r["awake"]["success"] for r in rows).to_dict(),
        "median_cpu_s_asleep": round(statistics.median(r["asleep"]["cpu_s"] for r in timed), 3),
        "median_cpu_s_awake": round(statistics.median(r["awake"]["cpu_s"] for r in timed), 3),
        "median_cpu_ratio_asleep_to_awake": round(statistics.median(ratios), 3),
        "differ": [r for r in rows if r["asleep"]["success"] != r["awake"]["success"]],
        "episodes": rows,
    }
    path = write_result("sleep", result)
    print(f"same verdict {Rate.from_dict(result['same_verdict'])}; success asleep "
          f"{Rate.from_dict(result['success_asleep'])}, awake {Rate.from_dict(result['success_awake'])}")
    ratio = result["median_cpu_ratio_asleep_to_awake"]
    print(f"median CPU per episode {result['median_cpu_s_asleep']:.2f} s asleep vs "
          f"{result['median_cpu_s_awake']:.2f} s awake (paired ratio {ratio}) -> {path}")
    for r in result["differ"]:
        print(f"  seed {r['seed']}: asleep {r['asleep']['reason']!r}, awake {r['awake']['reason']!r}")



if __name__ == "__main__":
    main()
