"""The nametk CLI: every command has help with an example; user errors exit 1 with a message."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from toolkit.cli import app, help_text

runner = CliRunner()


def _leaf_commands() -> list[list[str]]:
    import typer.main

    group = typer.main.get_command(app)
    found: list[list[str]] = []

    def walk(cmd, path: list[str]) -> None:  # type: ignore[no-untyped-def]
        subs = getattr(cmd, "commands", None)
        if subs:
            for name, sub in subs.items():
                walk(sub, [*path, name])
        else:
            found.append(path)

    walk(group, [])
    return found


@pytest.mark.parametrize("path", _leaf_commands(), ids=" ".join)
def test_every_command_has_help_with_an_example(path: list[str]) -> None:
    result = runner.invoke(app, [*path, "--help"])
    assert result.exit_code == 0, result.output
    assert "Example:" in result.output and "nametk" in result.output


def test_help_joins_the_lines_of_a_paragraph_and_keeps_examples_and_items() -> None:
    doc = """Summary that
    goes on.

    A paragraph
    of two lines.

    - an item
    - another

    Example:

        nametk run a.toml --out runs/a
        nametk run b.toml --out runs/b
    """
    assert help_text(doc) == (
        "Summary that goes on.\n\nA paragraph of two lines.\n\n- an item\n- another\n\nExample:\n\n"
        "    nametk run a.toml --out runs/a\n    nametk run b.toml --out runs/b"
    )


@pytest.mark.parametrize("path", _leaf_commands(), ids=" ".join)
def test_no_command_help_breaks_its_prose_mid_paragraph(path: list[str]) -> None:
    import typer.main

    command = typer.main.get_command(app)
    for name in path:
        command = command.commands[name]  # type: ignore[attr-defined]
    for paragraph in (command.help or "").split("\n\n"):
        later_lines = paragraph.splitlines()[1:]
        assert all(line.startswith((" ", "- ", "* ")) for line in later_lines), paragraph


def test_sim_scene_writes_views_and_a_contact_sheet(tmp_path: Path) -> None:
    result = runner.invoke(app, ["sim", "scene", "--seed", "4", "--objects", "3", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    for view in ("front", "back", "left", "right"):
        for suffix in ("rgb.png", "depth.png", "depth.npy", "mask.png", "json"):
            assert (tmp_path / f"{view}.{suffix}").is_file()
    assert (tmp_path / "contact_sheet.png").is_file()
    spec = json.loads((tmp_path / "scene.json").read_text())
    assert len(spec["objects"]) == 3
    boxes = json.loads((tmp_path / "front.json").read_text())
    assert {"intrinsics", "world_from_camera", "boxes"} <= boxes.keys()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["sim", "scene", "--objects", "-2", "--out", "x"], "--objects must be at least 1"),
        (["sim", "scene", "--include", "unicorn", "--out", "x"], "unknown object id 'unicorn'"),
        (["sim", "scene", "--objects", "45", "--out", "x"], "cannot place"),
        (["sim", "catalog", "--category", "spaceship"], "no catalog object has category"),
        (["predict", "--scene", "x", "--text", "pick it", "--view", "top"], "unknown view 'top'"),
        (["predict", "--scene", "x", "--text", "pick it"], "holds no 'front' view"),
    ],
)
def test_bad_input_exits_nonzero_with_a_clear_message(args: list[str], message: str, tmp_path: Path) -> None:
    result = runner.invoke(app, [a if a != "x" else str(tmp_path / "x") for a in args])
    assert result.exit_code == 1
    assert message in result.output
    assert not (tmp_path / "x").exists(), "nothing is written on bad input"


def test_predict_grounds_an_instruction_in_a_written_scene(tmp_path: Path) -> None:
    scene = tmp_path / "scene"
    made = runner.invoke(app, ["sim", "scene", "--seed", "4", "--objects", "3", "--out", str(scene)])
    assert made.exit_code == 0, made.output
    objects = [o["catalog_id"] for o in json.loads((scene / "scene.json").read_text())["objects"]]
    text = f"put the {objects[0].replace('_', ' ')} on the {objects[1].replace('_', ' ')}"
    overlay = tmp_path / "pred.png"
    args = ["predict", "--scene", str(scene), "--text", text, "--out", str(overlay), "--json"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    pred = json.loads(result.stdout.strip().splitlines()[-1])
    # The shipped checkpoint is loaded: a plain pick-and-place reads as one, with both roles.
    assert pred["instruction_class"] == "pick-and-place"
    assert sorted(p["entity_type"] for p in pred["phrases"]) == ["dst", "src"]
    assert abs(sum(pred["class_probs"].values()) - 1) < 1e-3
    assert pred["proposals_xyxy"], "the RGB-D proposals find the objects"
    for phrase in pred["phrases"]:
        start, end = phrase["start"], phrase["end"]
        assert text[start:end] == phrase["text"]
    from toolkit.dataset.images import read_rgb

    assert read_rgb(overlay).shape == (480, 640, 3)
