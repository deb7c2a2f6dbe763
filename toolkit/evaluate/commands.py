"""`nametk evaluate`: score checkpoints on a recorded run by replaying its trials."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from toolkit.executor_options import ExecutorOption, RayAddressOption, chosen_backend

if TYPE_CHECKING:
    from toolkit.evaluate.replay import ReplayConfig
    from toolkit.executor import Backend
    from toolkit.trials.pipeline import Manipulation


def evaluate(
    run_dir: Annotated[Path, typer.Argument(help="run folder written by `nametk run`")],
    out: Annotated[
        Path | None, typer.Option("--out", help="evaluation folder (default: RUN_DIR/eval)")
    ] = None,
    imdetr: Annotated[Path | None, typer.Option(help="I-MDETR checkpoint (default: the run's)")] = None,
    matcher: Annotated[Path | None, typer.Option(help="matcher checkpoint (default: the run's)")] = None,
    views: Annotated[
        int | None, typer.Option(help="views memorised per name, 1-4 (default: all recorded)")
    ] = None,
    scorer: Annotated[
        str | None,
        typer.Option(help="the matcher's scoring: svm (the paper's), cosine, svm+colour or cosine+colour "
                          "(default: the run's pipeline)"),
    ] = None,
    resim: Annotated[
        bool, typer.Option(help="re-simulate trials whose new targets differ from the recorded")
    ] = False,
    annotations: Annotated[
        Path | None,
        typer.Option(
            "--annotations",
            help="people's labels (a folder `nametk annotate pull` wrote) that judge the trials they cover "
            "(default: annotations/<RUN_DIR's folder name>/ under the working directory, when it exists "
            "and belongs to the run)",
        ),
    ] = None,
    ablation: Annotated[
        str | None,
        typer.Option(
            help="evaluate variants into one table: naming, views, matcher, scorer, match_rule, grammar, "
            "relations, checkpoint"
        ),
    ] = None,
    against: Annotated[
        Path | None, typer.Option(help="with --ablation checkpoint: I-MDETR checkpoint B")
    ] = None,
    workers: Annotated[int, typer.Option(help="workers")] = 2,
    executor: ExecutorOption = None,
    ray_address: RayAddressOption = None,
    progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
) -> None:
    """Replay a run's recorded trials through I-MDETR and the matcher and write the paper's metrics.

    Writes EVAL/trials.parquet (one row per trial) and EVAL/metrics.json (ICR, PR, BR, SR per condition,
    process and ambiguity, with n, k and 95% intervals; with vs without naming paired). Exits 1 when a
    recording could not be evaluated (the others are).

    Where people annotated trials (`nametk annotate pull`), their labels judge those trials instead of
    the simulator's truth; trials imported from a real robot are scored only from such labels (SR from
    the annotated outcome). The summary says how many trials people's labels judged.

    With --ablation, each variant is evaluated into OUT/<variant>/ and OUT/ablation.md holds the table
    (SR with intervals per variant and condition, paired differences against the first variant).

    Example:

        nametk evaluate runs/demo --out runs/demo/eval --workers 2

        nametk evaluate runs/robot --annotations annotations/robot --out runs/robot/eval

        nametk evaluate runs/demo --ablation views --out runs/demo/ablation-views

        nametk evaluate runs/paper_sim --ablation scorer --resim --out runs/paper_sim/ablation-scorer
    """
    from toolkit.errors import TrialError
    from toolkit.evaluate.evaluate import evaluate_run
    from toolkit.evaluate.metrics import summary_lines
    from toolkit.evaluate.replay import ReplayConfig
    from toolkit.trials.pipeline import MATCH_SCORERS

    if views is not None and not 1 <= views <= 4:
        raise TrialError(f"--views must be 1-4, got {views}")
    dirs = _run_checkpoints(run_dir) if imdetr is None or matcher is None else {}
    # The matcher decides as the run did unless told otherwise, so an unchanged model replays the recording.
    recorded = _recorded_manipulation(run_dir)
    scorer = scorer or recorded.match_scorer
    if scorer not in MATCH_SCORERS:
        raise TrialError(f"--scorer must be one of {', '.join(MATCH_SCORERS)}, got {scorer!r}")
    config = ReplayConfig(
        imdetr_dir=str((imdetr or Path(dirs["imdetr"])).resolve()),
        matcher_dir=str((matcher or Path(dirs["matcher"])).resolve()),
        views=views,
        match_rule=recorded.match_rule,
        match_scorer=scorer,
        resim=resim,
        annotations_dir=str(annotations.resolve()) if annotations is not None else "",
    )
    backend = chosen_backend(executor, ray_address)
    if ablation is not None:
        _ablation(run_dir, out or run_dir / f"ablation-{ablation}", ablation, config, against, workers,
                  backend, progress)
        return
    target = out or run_dir / "eval"
    table, metrics = evaluate_run(
        run_dir, target, config, workers=workers, backend=backend, progress=progress
    )
    typer.echo("\n".join(summary_lines(metrics)))
    errors = metrics["errors"]
    typer.echo(
        f"{len(table) - len(errors)}/{len(table)} trials evaluated in {metrics['wall_s']:.0f} s -> {target}"
    )
    if errors:
        for e in errors:
            typer.secho(f"error: {e['error']}", err=True, fg=typer.colors.RED)
        raise typer.Exit(code=1)


def _ablation(
    run_dir: Path, out: Path, ablation: str, config: ReplayConfig, against: Path | None, workers: int,
    backend: Backend, progress: bool,
) -> None:
    from toolkit.evaluate.ablation import run_ablation

    result = run_ablation(run_dir, out, ablation, config, against=against, workers=workers, backend=backend,
                          progress=progress)
    typer.echo((out / "ablation.md").read_text(encoding="utf-8"))
    typer.echo(f"{len(result['variants'])} variants -> {out}")


def _recorded_manipulation(run_dir: Path) -> Manipulation:
    """The [manipulation] settings the run was recorded with (the defaults where it does not say)."""
    import json

    from toolkit.tables import record_from_table
    from toolkit.trials.index import RUN_FILE
    from toolkit.trials.pipeline import Manipulation

    path = run_dir / RUN_FILE
    recorded = json.loads(path.read_text(encoding="utf-8")).get("pipeline", {}) if path.is_file() else {}
    table = recorded.get("manipulation")
    if table is None:  # an imported run: no trial of ours decided anything
        return Manipulation()
    if "match_scorer" not in table:  # recorded before the setting existed, when the SVM was the only scorer
        table = {**table, "match_scorer": "svm"}
    return record_from_table(Manipulation, table, where=f"{path} [manipulation]")


def _run_checkpoints(run_dir: Path) -> dict[str, str]:
    import json

    from toolkit.errors import TrialError
    from toolkit.trials.index import RUN_FILE

    path = run_dir / RUN_FILE
    if not path.is_file():
        raise TrialError(f"{run_dir} is not a run folder (no {RUN_FILE}; make one with `nametk run`)")
    provenance = json.loads(path.read_text(encoding="utf-8"))["provenance"]
    if "checkpoint_dirs" not in provenance:  # an imported real-robot run: its models were not ours
        from toolkit.trials.pipeline import Pipeline
        from toolkit.trials.run import checkpoint_dirs

        return {model: str(folder) for model, folder in checkpoint_dirs(Pipeline()).items()}
    return dict(json.loads(provenance["checkpoint_dirs"]))
