"""The `nametk` command line: one sub-app per stage, composed here.

Commands are thin: parse, call one library function, render. Library code
raises the toolkit's typed errors; `_reports_errors` turns them into a
message on stderr and exit code 1, here and nowhere else.
"""

from __future__ import annotations

import os

from toolkit.thread_pools import thread_pool_env

# Before anything loads numpy or torch (toolkit/thread_pools.py says why).
os.environ.update(thread_pool_env())

import functools
import inspect
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import typer

from toolkit.annotate import commands as annotate_commands
from toolkit.dataset import commands as data_commands
from toolkit.errors import NametkError
from toolkit.evaluate import commands as evaluate_commands
from toolkit.matcher import commands as matcher_commands
from toolkit.model import commands as model_commands
from toolkit.model import predict_command
from toolkit.recording import commands as logs_commands
from toolkit.report import commands as report_commands
from toolkit.ros2 import commands as ros2_commands
from toolkit.sim import commands as sim_commands
from toolkit.sim import pickplace_command
from toolkit.trials import commands as trial_commands
from toolkit.view import commands as view_commands

F = TypeVar("F", bound=Callable[..., Any])

# The checkout's demo pipeline (the README's quickstart runs the toolkit from its checkout).
DEMO_PIPELINE = Path(__file__).resolve().parent.parent / "pipelines" / "demo.toml"

def _reports_errors(fn: F) -> F:
    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except NametkError as exc:
            typer.secho(f"error: {exc}", err=True, fg=typer.colors.RED)
            raise typer.Exit(code=1) from exc

    return wrapper  # type: ignore[return-value]


def help_text(doc: str | None) -> str:
    """A command's docstring as its `--help`: each paragraph's lines joined into one, so that the
    terminal wraps the prose (typer keeps a docstring's single line breaks, and source lines wider
    than the terminal then wrap into ragged lines). Indented lines (the examples) and list items
    keep their own lines."""
    paragraphs = inspect.cleandoc(doc or "").split("\n\n")
    return "\n\n".join(_joined_lines(paragraph) for paragraph in paragraphs)


def _joined_lines(paragraph: str) -> str:
    lines: list[str] = []
    for line in paragraph.splitlines():
        keeps_its_line = line.startswith((" ", "- ", "* "))
        if lines and not keeps_its_line and not lines[-1].startswith(" "):
            lines[-1] += " " + line.strip()
        else:
            lines.append(line)
    return "\n".join(lines)


def _command(app: typer.Typer, name: str, fn: Callable[..., Any]) -> None:
    app.command(name, help=help_text(fn.__doc__))(_reports_errors(fn))


app = typer.Typer(
    name="nametk",
    help="Naming objects for vision-and-language manipulation: simulate, record, annotate, evaluate.",
    no_args_is_help=True,
    add_completion=False,
)
sim_app = typer.Typer(help="The MuJoCo tabletop world: catalog, scenes, robot.", no_args_is_help=True)
data_app = typer.Typer(
    help="Datasets: generate training data, build the eval set, import.", no_args_is_help=True
)
train_app = typer.Typer(help="Train the models (I-MDETR, the few-shot matcher).", no_args_is_help=True)
app.add_typer(sim_app, name="sim")
app.add_typer(data_app, name="data")
app.add_typer(train_app, name="train")
logs_app = typer.Typer(
    help="Trial recordings (MCAP): info, verify, recover, import-ros2.", no_args_is_help=True
)
app.add_typer(logs_app, name="logs")

_command(sim_app, "scene", sim_commands.scene)
_command(sim_app, "catalog", sim_commands.catalog)
_command(sim_app, "pick-place", pickplace_command.pick_place)
_command(data_app, "generate", data_commands.generate)
_command(data_app, "eval-set", data_commands.eval_set)
_command(data_app, "import", data_commands.import_)
_command(train_app, "imdetr", model_commands.imdetr)
_command(train_app, "roles", model_commands.roles)
_command(train_app, "text-heads", model_commands.text_heads)
_command(train_app, "matcher", matcher_commands.matcher)
_command(app, "predict", predict_command.predict)
_command(app, "run", trial_commands.run)
_command(app, "evaluate", evaluate_commands.evaluate)
_command(logs_app, "info", logs_commands.info)
_command(logs_app, "verify", logs_commands.verify)
_command(logs_app, "recover", logs_commands.recover)
_command(logs_app, "import-ros2", ros2_commands.import_ros2)
_command(app, "view", view_commands.view)
annotate_app = typer.Typer(
    help="Annotation in Label Studio: serve, push, pull, agreement.", no_args_is_help=True
)
app.add_typer(annotate_app, name="annotate")
for _name in ("serve", "stop", "push", "pull", "agreement", "invite"):
    _command(annotate_app, _name, getattr(annotate_commands, _name))
report_app = typer.Typer(
    cls=report_commands.DefaultsToBuild,
    help="Reports of an evaluation (nametk report EVAL_DIR), baselines and regression checks.",
    no_args_is_help=True,
)
app.add_typer(report_app, name="report")
_command(report_app, "build", report_commands.build)
_command(report_app, "compare", report_commands.compare)
_command(report_app, "baseline", report_commands.baseline)


@app.callback()
def _main(verbose: bool = typer.Option(False, "--verbose", "-v", help="Log progress details.")) -> None:
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING, format="%(name)s: %(message)s")


def _demo(
    out: str = typer.Option("out/demo", help="Where the demo writes its files."),
    workers: int = typer.Option(2, help="Worker processes for the trials."),
) -> None:
    """Run the main job on the small embedded default: `pipelines/demo.toml` (about 20 naming and
    manipulation trials over both conditions, each recorded into MCAP under OUT/run), then their
    replay through the models (OUT/run/eval) and its report (OUT/run/eval/report.md and report.html),
    after one 7-object scene with its 4 views (OUT/scene, for `nametk predict`).

    Example: nametk demo --out out/demo
    """
    run_dir = Path(out) / "run"
    sim_commands.scene(out=Path(out) / "scene", seed=0, objects=7, include=None, robot=True)
    trial_commands.run(pipeline=DEMO_PIPELINE, out=run_dir, workers=workers, progress=True)
    evaluate_commands.evaluate(run_dir=run_dir, out=run_dir / "eval", imdetr=None, matcher=None, views=None,
                               resim=False, workers=workers, progress=True)
    report_commands.build(eval_dir=run_dir / "eval", out=None, gallery=12)


_command(app, "demo", _demo)
