"""The paper protocol over several eval seeds: evaluations of `pipelines/paper_sim*.toml` runs pooled.

Each argument is an evaluation folder (`nametk evaluate RUN --out EVAL`); their per-trial tables
(`EVAL/trials.parquet`) are put together, pair ids prefixed by the folder so that instructions of
different seeds never pair, and scored by the evaluator's own functions
(`toolkit.evaluate.metrics`): manipulation SR per condition and subset with Wilson intervals,
naming SR per naming trial, and with vs without naming on the same instructions (McNemar's exact
test, paired bootstrap). Each evaluation's own figures are kept beside the pool.

    python -m bench.bench_paper_protocol reports/paper_sim reports/paper_sim_seed2027
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from bench.machine import write_result

SUBSETS = ("all", "unambiguous", "ambiguous")
TARGETS = {
    "with_naming SR all >= 0.80": ("with_naming", "all", 0.80),
    "with_naming SR ambiguous >= 0.75": ("with_naming", "ambiguous", 0.75),
}


def figures(table: Any) -> dict[str, Any]:
    """SR per condition and subset, naming SR, and the paired gains of one (pooled) trial table."""
    from toolkit.evaluate.metrics import paired_by_subset, subset
    from toolkit.evaluate.statistics import Rate

    scored = table[table["success"].notna()]
    manipulation = scored[scored["kind"] == "manipulation"]
    sr = {
        condition: {name: Rate.of(subset(group, name)["success"]).to_dict() for name in SUBSETS}
        for condition, group in manipulation.groupby("condition")
    }
    naming = scored[scored["kind"] == "naming"]
    paired = paired_by_subset(scored, SUBSETS)
    return {
        "manipulation_sr": sr,
        "naming_sr_per_trial": Rate.of(naming["success"]).to_dict(),
        "paired_with_minus_without": {name: c.to_dict() for name, c in paired.items()},
    }


def pooled_table(evaluations: list[Path]) -> Any:
    import pandas as pd

    tables = []
    for folder in evaluations:
        table = pd.read_parquet(folder / "trials.parquet")
        table["pair_id"] = folder.name + "/" + table["pair_id"].astype(str)
        table["evaluation"] = str(folder)
        tables.append(table)
    return pd.concat(tables, ignore_index=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("evaluations", type=Path, nargs="+", help="evaluation folders (nametk evaluate)")
    parser.add_argument("--name", default="paper_protocol", help="result file name under bench/results/")
    args = parser.parse_args()
    table = pooled_table(args.evaluations)
    per_evaluation = {}
    for folder in args.evaluations:
        run = json.loads((folder / "metrics.json").read_text()).get("run", {})
        provenance = run.get("provenance", {})
        per_evaluation[str(folder)] = {
            "run_id": run.get("run_id"),
            "pipeline": run.get("pipeline"),
            "seeds": json.loads(provenance.get("seeds", "{}")),
            "recorded_commit": provenance.get("git_commit"),
            **figures(table[table["evaluation"] == str(folder)]),
        }
    pooled = figures(table)
    checks = {
        label: pooled["manipulation_sr"][condition][name]["rate"] >= target
        for label, (condition, name, target) in TARGETS.items()
    }
    checks["gain on ambiguous >= +30 points"] = (
        pooled["paired_with_minus_without"]["ambiguous"]["difference"] >= 0.30
    )
    result = {"evaluations": per_evaluation, "pooled": pooled, "targets_met": checks}
    path = write_result(args.name, result)
    for name in SUBSETS:
        rates = pooled["manipulation_sr"]
        gain = pooled["paired_with_minus_without"][name]
        without, with_naming = _pct(rates["without_naming"][name]), _pct(rates["with_naming"][name])
        print(
            f"{name:<12} without {without}  with {with_naming}"
            f"  gain {100 * gain['difference']:+.1f} [{100 * gain['bootstrap95'][0]:+.1f}, "
            f"{100 * gain['bootstrap95'][1]:+.1f}] p = {gain['mcnemar_p']:.3g}"
        )
    print(f"naming SR {_pct(pooled['naming_sr_per_trial'])}; targets {checks}\n-> {path}")


def _pct(rate: dict[str, Any]) -> str:
    low, high = rate["wilson95"]
    return f"{100 * rate['rate']:.1f}% ({rate['k']}/{rate['n']}) [{100 * low:.1f}, {100 * high:.1f}]"


if __name__ == "__main__":
    main()
