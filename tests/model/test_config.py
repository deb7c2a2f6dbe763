"""Configs validate when built and round-trip through dicts; CLI help and errors; precision."""

from __future__ import annotations

from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from toolkit.errors import DatasetError, ModelError
from toolkit.model.commands import imdetr
from toolkit.model.config import IMDETRConfig, TrainConfig
from toolkit.model.dataset_io import load_grounding_samples
from toolkit.model.precision import cpu_has_fast_bf16, resolve_precision


def test_round_trip() -> None:
    config = TrainConfig(model=IMDETRConfig(input_hw=(96, 128), query_mode="learned"), epochs=3)
    assert TrainConfig.from_dict(config.to_dict()) == config


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"input_hw": (100, 128)}, "multiples of 16"),
        ({"d_model": 66}, "divisible"),
        ({"query_mode": "anchors"}, "query_mode"),
        ({"max_text_tokens": 1000}, "max_text_tokens"),
    ],
)
def test_bad_model_config(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ModelError, match=match):
        IMDETRConfig(**kwargs)  # type: ignore[arg-type]


def test_unknown_keys_are_rejected() -> None:
    with pytest.raises(ModelError, match="unknown IMDETRConfig keys: colour"):
        IMDETRConfig.from_dict({"colour": 1})
    with pytest.raises(ModelError, match="precision"):
        TrainConfig(precision="fp8")  # type: ignore[arg-type]


def test_precision_resolution(tmp_path: Path) -> None:
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("flags\t\t: fpu sse2 avx2\n")
    assert not cpu_has_fast_bf16(cpuinfo)
    cpuinfo.write_text("flags\t\t: fpu avx512f amx_bf16 amx_tile\n")
    assert cpu_has_fast_bf16(cpuinfo)
    assert not cpu_has_fast_bf16(tmp_path / "missing")
    assert resolve_precision("auto") in ("bf16", "fp32")
    assert resolve_precision("fp32") == "fp32"


def test_folder_without_dataset_is_a_dataset_error(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="not a dataset"):
        load_grounding_samples(tmp_path)


def test_command_help_and_error_exit(tmp_path: Path) -> None:
    app = typer.Typer()
    app.command()(imdetr)
    runner = CliRunner()
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    assert "nametk train imdetr --data" in result.output
    result = runner.invoke(app, ["--data", str(tmp_path), "--out", str(tmp_path / "o"), "--no-progress"])
    assert result.exit_code == 1
    assert "not a dataset" in result.output
