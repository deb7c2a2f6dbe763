"""The command-line options that choose an executor, defined once for every command that runs tasks
(`nametk data generate`, `nametk data eval-set`, `nametk run`, `nametk evaluate`)."""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated

import typer

from toolkit.errors import ConfigError
from toolkit.executor import Backend


class ExecutorName(StrEnum):
    process = "process"
    ray = "ray"


ExecutorOption = Annotated[
    ExecutorName | None,
    typer.Option(
        "--executor",
        help="process: a local pool of worker processes; ray: Ray actors, on a local Ray or the cluster "
        "at --ray-address (needs `pip install 'naming-toolkit\\[ray]'`); default: process, or the "
        "pipeline or datagen file's \\[run] executor",
        show_default=False,
    ),
]
RayAddressOption = Annotated[
    str | None,
    typer.Option(
        "--ray-address",
        metavar="HOST:PORT",
        help="the Ray cluster's head to join (or auto); without it --executor ray starts a local Ray",
    ),
]
WorkerOutputOption = Annotated[
    str | None,
    typer.Option(
        "--worker-output",
        metavar="URL",
        help="where workers that do not share --out's file system put their scenes before the driver "
        "moves them into --out: an fsspec URL (s3://bucket/prefix, file:///mnt/exchange)",
    ),
]


def chosen_backend(
    executor: ExecutorName | None, ray_address: str | None, *, default: Backend | None = None
) -> Backend:
    """The backend the options ask for; what they leave out comes from `default` (a file's [run]).
    ConfigError when --ray-address is given for the process pool."""
    base = default or Backend()
    name = executor.value if executor is not None else base.executor
    address = ray_address if ray_address is not None else (base.ray_address if name == "ray" else "")
    if address and name != "ray":
        raise ConfigError(f"--ray-address {address} needs --executor ray")
    return Backend(name, address)
