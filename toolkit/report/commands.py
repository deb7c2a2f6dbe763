"""`nametk report`: an evaluation as Markdown + HTML, and the regression check against a baseline."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer
from typer.core import TyperGroup


class DefaultsToBuild(TyperGroup):
    """`nametk report EVAL_DIR` means `nametk report build EVAL_DIR` (the common case stays short)."""

    def resolve_command(self, ctx: Any, args: list[str]) -> Any:
        if args and args[0] not in self.commands and not args[0].startswith("-"):
            args = ["build", *args]
        return super().resolve_command(ctx, args)


def build(
    eval_dir: Annotated[Path, typer.Argument(help="evaluation folder written by `nametk evaluate`")],
    out: Annotated[Path | None, typer.Option(help="report folder (default: EVAL_DIR)")] = None,
    gallery: Annotated[int, typer.Option(help="failed trials shown in the gallery")] = 12,
) -> None:
    """Write report.md (with figures/*.png) and a self-contained report.html for an evaluation.

    The report has Table I in the paper's layout with the paper's numbers beside ours, the paired
    with-vs-without-naming comparison, charts with 95% intervals, the confusion matrix of instruction
    classes, the failure taxonomy, a failure gallery and the provenance of run and checkpoints.

    Example:

        nametk report runs/demo/eval
    """
    from toolkit.report.build import Evaluation, build_report
    from toolkit.report.document import write_report

    report = build_report(Evaluation.load(eval_dir), gallery=gallery)
    md, page = write_report(report, out or eval_dir)
    typer.echo(f"wrote {md} and {page}")


def compare(
    new: Annotated[Path, typer.Argument(help="metrics.json of the new evaluation (or its folder)")],
    base: Annotated[Path, typer.Argument(help="baseline: a baseline file or another metrics.json")],
    show: Annotated[str, typer.Option(help="rows to print: all, or changed (any difference)")] = "all",
) -> None:
    """Compare an evaluation with a baseline metric by metric; exit 1 if any metric regressed.

    A drop is a regression only when a one-sided test at 5% says it is not chance: paired on the
    per-trial outcomes where both sides have them, else on the two intervals (the rule is printed).

    Example:

        nametk report compare runs/ci/eval/metrics.json reports/baseline.json
    """
    from toolkit.report.compare import DELTA_HEADER, TOLERANCE, compare, delta_rows, load_scored

    if show not in ("all", "changed"):
        raise typer.BadParameter(f"--show must be all or changed, got {show!r}")
    deltas = compare(load_scored(new), load_scored(base))
    if show == "changed":
        deltas = [d for d in deltas if (d.new.k, d.new.n) != (d.base.k, d.base.n)]
    _print_table(DELTA_HEADER, delta_rows(deltas))
    regressions = [d for d in deltas if d.regression]
    typer.echo(f"tolerance: {TOLERANCE}")
    if regressions:
        typer.secho(f"{len(regressions)} metric(s) regressed against {base}", err=True, fg=typer.colors.RED)
        raise typer.Exit(code=1)
    typer.echo(f"no regression against {base} ({len(deltas)} rates compared)")


def baseline(
    eval_dir: Annotated[Path, typer.Argument(help="evaluation folder written by `nametk evaluate`")],
    out: Annotated[Path, typer.Option(help="baseline file to write")] = Path("reports/baseline.json"),
) -> None:
    """Write a baseline file (rates + per-trial outcomes) that `nametk report compare` tests against.

    Example:

        nametk report baseline runs/ci/eval --out reports/baseline.json
    """
    from toolkit.report.compare import baseline_of

    content = baseline_of(eval_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(content, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    typer.echo(f"wrote {out} ({len(content['outcomes'])} trials)")


def _print_table(header: tuple[str, ...], rows: list[tuple[str, ...]]) -> None:
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)]
    for line in (header, tuple("-" * w for w in widths), *rows):
        typer.echo("  ".join(c.ljust(w) for c, w in zip(line, widths, strict=True)).rstrip())
