"""Stiff container floors, before and after: two recordings of the same pipeline, trial by trial.

RGB-D proposals take a container's 5-6 mm floor for the table, so the place skill lets go above the
rim. At MuJoCo's default contact stiffness a toy's thin base then sank through the floor to the
table, and the judge said "place failed". Container floors now use
`toolkit.sim.objects.FLOOR_SOLREF`. This compares a run recorded before that change with one of
the same pipeline recorded after it, trial by trial: the same eval set, the same models. It reports
how many verdicts are the same, each one that changed (with the episode's reason before and after),
and SR and the place failures per condition.

    nametk run pipelines/paper_sim_seed2028.toml --out runs/paper_sim_seed2028   # after the change
    python -m bench.bench_floors runs/paper_sim_seed2028_before_floors runs/paper_sim_seed2028
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import pandas as pd

from bench.machine import write_result
from toolkit.evaluate.statistics import Rate
from toolkit.recording.reader import open_trial
from toolkit.sim.objects import FLOOR_SOLREF
from toolkit.trials.index import read_index


def episode_reason(run_dir: Path, trial_file: str) -> str:
    """The judge's words for a trial's episode ("" where nothing was executed)."""
    (outcome,) = open_trial(run_dir / trial_file).json_messages("/trial/outcome")
    return str((outcome["details"].get("episode") or {}).get("reason", ""))


def by_condition(table: pd.DataFrame) -> dict[str, Any]:
    manipulation = table[table["kind"] == "manipulation"]
    return {condition: {"SR": Rate.of(group["success"].astype(bool)).to_dict(),
                        "place_failed": int((group["reason"] == "place failed").sum())}
            for condition, group in manipulation.groupby("condition")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path, help="run recorded before container floors were stiff")
    parser.add_argument("after", type=Path, help="the same pipeline recorded after")
    args = parser.parse_args()
    before, after = (read_index(d).set_index("trial_id") for d in (args.before, args.after))
    both = before.index.intersection(after.index)
    same = Rate.of(before.loc[t, "success"] == after.loc[t, "success"] for t in both)
    changed = [{"trial_id": t, "kind": before.loc[t, "kind"], "condition": before.loc[t, "condition"],
                "before": bool(before.loc[t, "success"]), "after": bool(after.loc[t, "success"]),
                "before_reason": episode_reason(args.before, before.loc[t, "file"]),
                "after_reason": episode_reason(args.after, after.loc[t, "file"])}
               for t in both if before.loc[t, "success"] != after.loc[t, "success"]]
    result = {
        "before": str(args.before),
        "after": str(args.after),
        "floor_solref": list(FLOOR_SOLREF),
        "trials_in_both": len(both),
        "same_verdict": same.to_dict(),
        "failure_to_success": sum(not c["before"] and c["after"] for c in changed),
        "success_to_failure": sum(c["before"] and not c["after"] for c in changed),
        "by_condition": {"before": by_condition(before.loc[both]), "after": by_condition(after.loc[both])},
        "changed": changed,
        "command": f"python -m bench.bench_floors {args.before} {args.after}",
    }
    path = write_result("floors", result)
    print(f"same verdict: {same}; failure -> success {result['failure_to_success']}, "
          f"success -> failure {result['success_to_failure']}")
    for when in ("before", "after"):
        for condition, facts in result["by_condition"][when].items():
            print(f"  {when:<6} {condition:<15} SR {Rate.from_dict(facts['SR'])}  "
                  f"place failed {facts['place_failed']}")
    for c in changed:
        print(f"  {c['trial_id']}: {c['before_reason']!r} -> {c['after_reason']!r}")
    print(f"-> {path}")


if __name__ == "__main__":
    main()
