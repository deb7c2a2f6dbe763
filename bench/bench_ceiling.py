"""The physical ceiling: pick-and-place with ground-truth boxes on the eval protocol's own pairs.

Every pick-and-place instruction of an eval set (`nametk data eval-set`, made
here on fresh seeds and kept under `--data-root`) is run once as a scripted
episode in its own scene and its own view (the view the instruction was
written for, as a trial uses it), the skills given the simulator's boxes and
instance mask for its src and dst: what no perception can beat. The figure is
the success rate over the destinations the source fits (target >= 95%, with
its 95% Wilson interval); the planned stress share of awkward destinations
(`placement = "awkward"`) is reported apart, as is each kind of support.

    nice -n 10 python -m bench.bench_ceiling --seed 301 --seed 302 --workers 2

`--limit N` runs the first N instructions of each eval set (for development).
`--baseline OLD.json` (an earlier result of this benchmark, e.g. from before a physics change)
adds how many of the same episodes got the same verdict, and which did not.
Each finished episode is appended to `<data-root>/<name>.episodes.jsonl`; the
same command again runs only the episodes not there yet (a long run on
shared cores can be stopped and resumed), and `--summary-only` writes the
result of what is there.
"""

from __future__ import annotations

import argparse
import itertools
import json
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import toolkit.sim  # noqa: F401  (selects MUJOCO_GL before mujoco loads)
from bench.machine import write_result
from toolkit.errors import NametkError
from toolkit.evaluate.statistics import Rate
from toolkit.progress import progress_bar

DEFAULT_ROOT = Path("out/ceiling")


@dataclass(frozen=True)
class Episode:
    """One eval-set instruction to run with ground-truth boxes (picklable, self-describing)."""

    eval_seed: int
    instruction_id: str
    scene_json: str
    src_index: int
    dst_index: int
    view: str
    placement: str
    ambiguity: str
    text: str

    @property
    def name(self) -> str:
        return f"seed {self.eval_seed} {self.instruction_id}"


def episodes_of(root: Path, seed: int, limit: int | None) -> list[Episode]:
    """The eval set of `seed` under `root` (made when missing, resumed when partial), as episodes."""
    from toolkit.dataset.eval_set import make_eval_set
    from toolkit.dataset.layout import SCENE_SPEC
    from toolkit.dataset.reader import open_dataset
    from toolkit.executor import make_executor

    folder = root / f"eval_seed{seed}"
    with make_executor(2) as executor:
        make_eval_set(folder, seed=seed, executor=executor, progress=True)
    dataset = open_dataset(folder)
    out = []
    for ins in dataset.iter_instructions(condition="without_naming"):
        if ins.instruction_class != "pick-and-place" or ins.src_index is None or ins.dst_index is None:
            continue
        scene_dir = dataset.root / str(dataset.scene_row(ins.scene_id)["dir"])
        out.append(
            Episode(
                eval_seed=seed,
                instruction_id=str(ins.meta["instruction_id"]),
                scene_json=str(scene_dir / SCENE_SPEC),
                src_index=ins.src_index,
                dst_index=ins.dst_index,
                view=ins.view,
                placement=ins.placement,
                ambiguity=ins.ambiguity,
                text=ins.text,
            )
        )
    return out[:limit] if limit else out


def run_episode(episode: Episode) -> dict[str, Any]:
    """The episode with the simulator's boxes and mask in the instruction's view (worker side)."""
    from toolkit.sim.catalog import default_catalog
    from toolkit.sim.pickplace import run_scene_episode
    from toolkit.sim.scene import SceneSpec

    catalog = default_catalog()
    spec = SceneSpec.load(Path(episode.scene_json))
    row: dict[str, Any] = {
        "eval_seed": episode.eval_seed,
        "instruction_id": episode.instruction_id,
        "src": spec.catalog_ids[episode.src_index],
        "dst": spec.catalog_ids[episode.dst_index],
        "view": episode.view,
        "placement": episode.placement,
        "ambiguity": episode.ambiguity,
        "text": episode.text,
    }
    wall0, cpu0 = time.perf_counter(), time.process_time()
    try:
        _, outcome = run_scene_episode(
            spec, catalog, src_index=episode.src_index, dst_index=episode.dst_index, view=episode.view
        )
    except NametkError as exc:  # src or dst not seen in the view: a failed episode, not a crash
        return {
            **row,
            "success": False,
            "reason": "not visible",
            "error": str(exc),
            "stage": "",
            "pick_attempts": 0,
            "wall_s": time.perf_counter() - wall0,
            "cpu_s": time.process_time() - cpu0,
        }
    return {
        **row,
        "success": outcome.success,
        "reason": outcome.reason,
        "error": outcome.error,
        "stage": outcome.stage,
        "pick_attempts": outcome.pick_attempts,
        "held_right_object": outcome.held_index == episode.src_index,
        "wall_s": time.perf_counter() - wall0,
        "cpu_s": time.process_time() - cpu0,
    }


def summarise(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Rates over the fitting share (the ceiling), the stress share, each support kind and each seed."""
    fitting = [r for r in rows if r["placement"] != "awkward"]
    by_placement = {
        p: Rate.of(r["success"] for r in rows if r["placement"] == p).to_dict()
        for p in sorted({r["placement"] for r in rows})
    }
    by_seed = {
        str(s): Rate.of(r["success"] for r in fitting if r["eval_seed"] == s).to_dict()
        for s in sorted({r["eval_seed"] for r in rows})
    }
    return {
        "ceiling": Rate.of(r["success"] for r in fitting).to_dict(),
        "target": ">= 0.95 over destinations the source fits",
        "all_pick_and_place": Rate.of(r["success"] for r in rows).to_dict(),
        "stress_share": Rate.of(r["success"] for r in rows if r["placement"] == "awkward").to_dict(),
        "by_placement": by_placement,
        "fitting_by_seed": by_seed,
        "median_wall_s_per_episode": statistics.median(r["wall_s"] for r in rows),
        "median_cpu_s_per_episode": statistics.median(r["cpu_s"] for r in rows),
        "retried_episodes": sum(r["pick_attempts"] > 1 for r in rows),
        "failures": [r for r in rows if not r["success"]],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--seed",
        type=int,
        action="append",
        dest="seeds",
        help="eval-set seed (repeat; default 301 and 302, never used for tuning)",
    )
    parser.add_argument("--data-root", type=Path, default=DEFAULT_ROOT, help="where the eval sets are kept")
    parser.add_argument("--limit", type=int, default=None, help="first N instructions per eval set")
    parser.add_argument("--workers", type=int, default=2, help="episode processes")
    parser.add_argument("--name", default="ceiling", help="result file name under bench/results/")
    parser.add_argument("--summary-only", action="store_true", help="summarise the episodes run so far")
    parser.add_argument("--baseline", type=Path, default=None,
                        help="an earlier result JSON of this benchmark: compare verdicts episode by episode")
    args = parser.parse_args()
    from toolkit.executor import make_executor

    seeds = args.seeds or [301, 302]
    per_seed = [episodes_of(args.data_root, seed, args.limit) for seed in seeds]
    # Seeds interleaved, so that a run stopped early has sampled both alike.
    episodes = [e for group in itertools.zip_longest(*per_seed) for e in group if e is not None]
    log_path = args.data_root / f"{args.name}.episodes.jsonl"
    rows = _finished(log_path, episodes)
    done = {(r["eval_seed"], r["instruction_id"]) for r in rows}
    todo = [] if args.summary_only else [e for e in episodes if (e.eval_seed, e.instruction_id) not in done]
    t0 = time.perf_counter()
    with progress_bar() as bar, make_executor(args.workers) as executor, log_path.open("a") as log_file:
        task = bar.add_task("ceiling episodes", total=len(episodes), completed=len(rows))
        for row in executor.map_unordered(run_episode, todo):
            rows.append(row)
            log_file.write(json.dumps(row) + "\n")
            log_file.flush()
            ok = sum(r["success"] for r in rows)
            bar.update(task, advance=1, description=f"ceiling episodes ({ok} ok)")
    rows.sort(key=lambda r: (r["eval_seed"], r["instruction_id"]))
    result = {
        "seeds": seeds,
        "limit": args.limit,
        "planned": len(episodes),
        "run": len(rows),
        "wall_s_this_call": time.perf_counter() - t0,
        **summarise(rows),
        **({"agreement_with_baseline": agreement(rows, args.baseline)} if args.baseline else {}),
        "episodes": rows,
    }
    path = write_result(args.name, result, "gymnasium-robotics")
    print(f"{len(rows)} of {len(episodes)} planned episodes run")
    print(f"ceiling (destinations the source fits): {Rate.from_dict(result['ceiling'])} (target >= 95%)")
    print(
        f"all pick-and-place: {Rate.from_dict(result['all_pick_and_place'])}; "
        f"stress share (awkward): {Rate.from_dict(result['stress_share'])}"
    )
    for placement, rate in result["by_placement"].items():
        print(f"  {placement or 'unknown':8} {Rate.from_dict(rate)}")
    if args.baseline:
        same = result["agreement_with_baseline"]["same_verdict"]
        print(f"same verdict as {args.baseline}: {Rate.from_dict(same)}")
    for r in result["failures"]:
        print(
            f"  failed {r['eval_seed']} {r['instruction_id']} [{r['placement']}] {r['src']} -> {r['dst']} "
            f"({r['view']}): {r['reason']} {r['error']}"
        )
    print(
        f"median {result['median_wall_s_per_episode']:.1f} s wall, "
        f"{result['median_cpu_s_per_episode']:.1f} s CPU per episode; "
        f"{result['retried_episodes']} re-grasped -> {path}"
    )


def agreement(rows: Sequence[dict[str, Any]], baseline: Path) -> dict[str, Any]:
    """Episodes of `rows` also in the `baseline` result: how many got its verdict, the others listed."""
    before = {(r["eval_seed"], r["instruction_id"]): r for r in json.loads(baseline.read_text())["episodes"]}
    pairs = [(r, before[(r["eval_seed"], r["instruction_id"])]) for r in rows
             if (r["eval_seed"], r["instruction_id"]) in before]
    cpu_ratio = [new["cpu_s"] / old["cpu_s"] for new, old in pairs if old["cpu_s"] > 0]
    return {
        "baseline": str(baseline),
        "baseline_date": json.loads(baseline.read_text())["machine"]["date"],
        "same_verdict": Rate.of(new["success"] == old["success"] for new, old in pairs).to_dict(),
        "median_cpu_ratio_to_baseline": round(statistics.median(cpu_ratio), 3) if cpu_ratio else None,
        "differ": [{"eval_seed": new["eval_seed"], "instruction_id": new["instruction_id"],
                    "src": new["src"], "dst": new["dst"], "placement": new["placement"],
                    "now": new["reason"], "baseline": old["reason"]}
                   for new, old in pairs if new["success"] != old["success"]],
    }


def _finished(log_path: Path, episodes: Sequence[Episode]) -> list[dict[str, Any]]:
    """Rows of the planned episodes already in the log (the last row of each)."""
    planned = {(e.eval_seed, e.instruction_id) for e in episodes}
    found: dict[tuple[int, str], dict[str, Any]] = {}
    if log_path.exists():
        for line in log_path.read_text().splitlines():
            row = json.loads(line)
            key = (int(row["eval_seed"]), str(row["instruction_id"]))
            if key in planned:
                found[key] = row
    return list(found.values())



if __name__ == "__main__":
    main()
