"""Benchmark: few-shot identification with 1, 2 and 4 memorised views, ArcFace scorers vs a baseline, by tier.

Episodes follow the paper's naming procedure (toolkit/matcher/evaluation.py):
memorise the target from 1/2/4 views of a scene where it stands alone, then
find it among the RGB-D proposals of a different 6-8-object scene; also
query a scene without it ("not found"). Two tiers: easy (the scene holds a
same-category object, which in this catalog differs clearly in colour or
size) and hard (a twin of the target: the same product in another colourway
or the same shape in a nearby body colour, under one nuisance in turn: none,
the target partly occluded, a view that was not memorised, another lamp).
Seeds are held out from training (>= EVAL_SEED_BASE). Methods run side by
side on the same episodes: ArcFace + SVM (the paper's), ArcFace + cosine,
both again with the table-relative colour term (toolkit/matcher/colour.py),
frozen EfficientNet-Lite0 + cosine (training-free baseline). Accuracies come
with n, k and a 95% Wilson interval (toolkit/evaluate/statistics.py), per
tier, and per case of the hard tier.

With --calibrate the run (use another --seed-base than the benchmark's)
picks the "found" thresholds that maximise balanced found/not-found accuracy
and writes them into the checkpoint's JSON.

Run:  .venv/bin/python -m bench.bench_matcher --episodes 120 --hard-episodes 120
      .venv/bin/python -m bench.bench_matcher --episodes 0 --hard-episodes 120 --seed-base 970000000 \
          --no-baseline --name matcher_hard_colour_seed970M   (the hard tier on seeds of its own)
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.machine import write_result
from toolkit.evaluate.statistics import Rate
from toolkit.matcher.checkpoint import load_embedder, shipped_checkpoint_dir, write_match_defaults
from toolkit.matcher.colour import scene_signatures
from toolkit.matcher.dataset import EVAL_SEED_BASE
from toolkit.matcher.embedders import EfficientNetEmbedder, Embedder
from toolkit.matcher.evaluation import TIERS, Episode, QueryView, build_episode, build_hard_episode
from toolkit.matcher.matching import FewShotMatcher, MatchConfig
from toolkit.matcher.memory import ObjectMemory
from toolkit.trials.run import portable_path

VIEW_COUNTS = (1, 2, 4)
NAME = "Maru chan"


def timed_find(matcher: FewShotMatcher, view: QueryView) -> tuple[Any, float, float]:
    """The whole query path (crop, embed, SVM) with its wall and CPU milliseconds."""
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    f = view.frame
    result = matcher.find(NAME, f.rgb, f.depth_m, list(view.proposals), intrinsics=f.intrinsics)
    return result, (time.perf_counter() - t_wall) * 1000, (time.process_time() - t_cpu) * 1000


def evaluate(method: str, embedder: Embedder, config: MatchConfig, episodes: list[Episode]) -> dict[str, Any]:
    rows: dict[int, list[dict[str, Any]]] = {k: [] for k in VIEW_COUNTS}
    for ep in episodes:
        # Embed each crop once; the view counts reuse the embeddings (only the timed query re-embeds).
        memory_emb = embedder.embed(list(ep.memory_crops))
        query_emb, absent_emb = embedder.embed(list(ep.query.crops)), embedder.embed(list(ep.absent.crops))
        query_col, absent_col = scene_signatures(ep.query.crops), scene_signatures(ep.absent.crops)
        for k in VIEW_COUNTS:
            with ObjectMemory(":memory:") as memory:
                for crop, emb in zip(ep.memory_crops[:k], memory_emb[:k], strict=True):
                    memory.add_view(NAME, crop, embedding=emb, model_id=embedder.model_id)
                matcher = FewShotMatcher(embedder, memory, config=config)
                present = matcher.match_embeddings(NAME, query_emb, [p.box_xyxy for p in ep.query.proposals],
                                                   colours=query_col)
                absent = matcher.match_embeddings(NAME, absent_emb, [p.box_xyxy for p in ep.absent.proposals],
                                                  colours=absent_col)
                wall_ms = cpu_ms = float("nan")
                if k == VIEW_COUNTS[-1]:
                    timed, wall_ms, cpu_ms = timed_find(matcher, ep.query)
                    assert timed.index == present.index
            rows[k].append({"correct": ep.query.correct(present.index), "proposed": ep.query.target_proposed,
                            "found": present.found, "absent_found": absent.found,
                            "score": present.score, "similarity": present.similarity,
                            "absent_score": absent.score, "absent_similarity": absent.similarity,
                            "wall_ms": wall_ms, "cpu_ms": cpu_ms, "target": ep.target_id, "tier": ep.tier,
                            "case": ep.case, "seed": ep.seed})
    by_tier = {tier: {str(k): summarise([r for r in v if r["tier"] == tier]) for k, v in rows.items()}
               for tier in TIERS if any(r["tier"] == tier for r in rows[VIEW_COUNTS[0]])}
    hard_cases = sorted({r["case"] for r in rows[VIEW_COUNTS[0]] if r["tier"] == "hard"})
    by_case = {case: {str(k): Rate.of(r["correct"] for r in v if r["case"] == case).to_dict()
                      for k, v in rows.items()} for case in hard_cases}
    return {"method": method, "by_tier": by_tier, "hard_by_case": by_case, "_rows": rows}


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(rows)
    proposed = [r for r in rows if r["proposed"]]
    accuracy = Rate.of(r["correct"] for r in rows)
    return {
        "n": n,
        "identification_accuracy": round(accuracy.value, 4),
        "identification": accuracy.to_dict(),
        "accuracy_when_proposed": round(sum(r["correct"] for r in proposed) / max(1, len(proposed)), 4),
        "n_proposed": len(proposed),
        "correct_and_found": round(sum(r["correct"] and r["found"] for r in rows) / n, 4),
        "absent_rejected": Rate.of(not r["absent_found"] for r in rows).to_dict(),
        **_latency(rows),
        "misses": sorted({f"{r['target']} (seed {r['seed']}, {r['case']})"
                          for r in rows if not r["correct"]}),
    }


def _latency(rows: list[dict[str, Any]]) -> dict[str, float]:
    timed = [r for r in rows if r["wall_ms"] == r["wall_ms"]]  # NaN where the query was not timed
    if not timed:
        return {}
    return {"median_query_ms_wall": round(statistics.median(r["wall_ms"] for r in timed), 1),
            "median_query_ms_cpu": round(statistics.median(r["cpu_ms"] for r in timed), 1)}


def calibrate(rows: list[dict[str, Any]]) -> dict[str, float]:
    """Thresholds maximising (found rate on correct answers + rejection rate on absent scenes) / 2."""
    pos = [(r["score"], r["similarity"]) for r in rows if r["correct"]]
    neg = [(r["absent_score"], r["absent_similarity"]) for r in rows]
    best = (-1.0, 0.0, 0.0)
    for t in np.quantile([p[0] for p in pos + neg], np.linspace(0, 1, 41)):
        for c in np.linspace(0.0, 0.95, 39):
            tp = np.mean([s >= t and m >= c for s, m in pos])
            tn = np.mean([not (s >= t and m >= c) for s, m in neg])
            if (tp + tn) / 2 > best[0]:
                best = ((tp + tn) / 2, float(t), float(c))
    return {"threshold": round(best[1], 4), "cosine_threshold": round(best[2], 4),
            "balanced_accuracy": float(best[0])}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=60, help="easy-tier episodes")
    parser.add_argument("--hard-episodes", type=int, default=None,
                        help="hard-tier episodes (default: --episodes)")
    parser.add_argument("--seed-base", type=int, default=EVAL_SEED_BASE)
    parser.add_argument("--checkpoint", type=Path, default=None)
    parser.add_argument("--calibrate", action="store_true", help="write found-thresholds into the checkpoint")
    parser.add_argument("--no-baseline", action="store_true")
    parser.add_argument("--name", default="matcher", help="result file name under bench/results/")
    parser.add_argument("--threads", type=int, default=1,
                        help="torch threads for queries (one query is a batch of ~8 crops: a second thread "
                             "only adds synchronisation on shared cores)")
    args = parser.parse_args()
    if args.calibrate and args.episodes == 0:
        parser.error("--calibrate sets the thresholds on easy episodes: give --episodes N (N > 0)")
    import torch

    torch.set_num_threads(args.threads)

    import toolkit.sim  # noqa: F401
    from toolkit.matcher.checkpoint import read_config
    from toolkit.sim.catalog import default_catalog

    catalog = default_catalog()
    hard_requested = args.episodes if args.hard_episodes is None else args.hard_episodes
    t0 = time.perf_counter()
    easy = [build_episode(i, catalog, seed_base=args.seed_base) for i in range(args.episodes)]
    hard = [build_hard_episode(i, catalog, seed_base=args.seed_base) for i in range(hard_requested)]
    episodes = [e for e in (*easy, *hard) if e is not None]
    render_s = time.perf_counter() - t0
    folder = args.checkpoint or shipped_checkpoint_dir()
    defaults = {k: float(v) for k, v in read_config(folder).get("match", {}).items()
                if k in ("svm_c", "threshold", "cosine_threshold")}
    arcface = load_embedder(folder)
    methods: list[tuple[str, Embedder, MatchConfig]] = [
        ("arcface+svm", arcface, MatchConfig(scorer="svm", **defaults)),
        ("arcface+cosine", arcface, MatchConfig(scorer="cosine", **defaults)),
        ("arcface+svm+colour", arcface, MatchConfig(scorer="svm+colour", **defaults)),
        ("arcface+cosine+colour", arcface, MatchConfig(scorer="cosine+colour", **defaults)),
    ]
    if not args.no_baseline:
        methods.append(("efficientnet-lite0+cosine", EfficientNetEmbedder(), MatchConfig(scorer="cosine")))
    results = [evaluate(name, emb, cfg, episodes) for name, emb, cfg in methods]
    if args.calibrate:
        found = calibrate([r for r in results[0]["_rows"][4] if r["tier"] == "easy"])
        write_match_defaults(folder, {"threshold": found["threshold"],
                                      "cosine_threshold": found["cosine_threshold"]})
        print("calibrated:", found)
    for r in results:
        easy = [x for x in r["_rows"][4] if x["tier"] == "easy"]
        if "efficientnet" in r["method"] and easy:
            r["calibrated_thresholds_4_views"] = calibrate(easy)
        r.pop("_rows")
    report = {
        "task": "memorise from a lone-object scene, find among the proposals of a 6-8-object scene "
                "with a same-category distractor (easy) or a twin of the target under a nuisance (hard)",
        "checkpoint": portable_path(folder),
        "seed_base": args.seed_base,
        "episodes_requested": {"easy": args.episodes, "hard": hard_requested},
        "episodes": {tier: sum(e.tier == tier for e in episodes) for tier in TIERS},
        "target": "hard tier, 4 views: >= 95%",
        "render_s": round(render_s, 1),
        "torch_threads": args.threads,
        "match_defaults": defaults,
        "command": f".venv/bin/python -m bench.bench_matcher --episodes {args.episodes}"
                   + f" --hard-episodes {hard_requested}"
                   + (f" --seed-base {args.seed_base}" if args.seed_base != EVAL_SEED_BASE else "")
                   + (" --no-baseline" if args.no_baseline else "")
                   + (f" --name {args.name}" if args.name != "matcher" else ""),
        "results": results,
    }
    if not args.calibrate:
        print("wrote", write_result(args.name, report, "scikit-learn"))
    for r in results:
        for tier, by_views in r["by_tier"].items():
            line = ", ".join(f"{k} views {_rate(v['identification'])}" for k, v in by_views.items())
            four = by_views["4"]
            print(f"{r['method']:26s} {tier:5s} {line}; absent rejected (4 views) "
                  f"{_rate(four['absent_rejected'])}; median query {four.get('median_query_ms_cpu')} ms CPU")
        for case, by_views in r["hard_by_case"].items():
            print(f"{'':26s}   {case:24s} 4 views {_rate(by_views['4'])}")


def _rate(d: dict[str, Any]) -> str:
    return str(Rate(k=int(d["k"]), n=int(d["n"])))


if __name__ == "__main__":
    main()
