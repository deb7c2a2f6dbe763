"""`nametk logs import-ros2`: real-robot ROS 2 bags into a run folder of trial recordings."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def import_ros2(
    bags: Annotated[
        list[Path],
        typer.Argument(help="rosbag2 folders (MCAP or SQLite 3) or .mcap / .db3 files, one run from all"),
    ],
    mapping: Annotated[
        Path,
        typer.Option(
            "--map", help="mapping file (TOML): topics, camera, trial split", exists=True, dir_okay=False
        ),
    ],
    out: Annotated[Path, typer.Option("--out", help="the run folder to write (must not exist yet)")],
    progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
) -> None:
    """Import real-robot recordings (ROS 2 bags) as trials: one MCAP per trial in this toolkit's schema
    and trials.parquet, each trial naming its bag (path and sha256), with no simulator truth.

    RGB and depth are paired by nearest capture time within the mapping's tolerance (the pairing error
    is reported); depth from a separate depth camera is registered to the colour camera through tf, or
    the import stops and says why. Nothing is written unless every trial is.

    Example:

        nametk logs import-ros2 bags/trial_01 --map pipelines/ros2_realsense.toml --out runs/robot
    """
    from toolkit.progress import progress_bar
    from toolkit.ros2.bag import open_bag
    from toolkit.ros2.importer import import_bags
    from toolkit.ros2.mapping import load_mapping

    config = load_mapping(mapping)
    if progress:
        total = 0
        for bag in bags:
            with open_bag(bag, ros_distro=config.bag.ros_distro) as opened:
                topics = opened.topics()
            total += sum(topics[t].count for t in (config.camera.color, config.camera.depth) if t in topics)
        with progress_bar() as bar:
            task = bar.add_task("images read", total=total)
            summary = import_bags(bags, config, out, advance=lambda n: bar.advance(task, n))
            bar.update(task, completed=total)
    else:
        summary = import_bags(bags, config, out)
    for done in summary.bags:
        registered = "depth registered to colour" if done.registered else "depth already aligned to colour"
        size_mb = done.size_bytes / 1e6
        typer.echo(f"{done.path} ({done.storage}, {size_mb:.1f} MB, sha256 {done.sha256[:12]}...)")
        typer.echo(f"  {len(done.trial_ids)} trials; {registered}")
        typer.echo(f"  {done.pairing.line()}")
    mb_s = summary.bytes_read / 1e6 / summary.wall_s if summary.wall_s > 0 else float("nan")
    typer.echo(
        f"{summary.trials} trials -> {summary.run_dir} ({summary.bytes_written / 1e6:.1f} MB written, "
        f"{summary.wall_s:.1f} s, {mb_s:.0f} MB/s of bag); nobody has judged them yet: "
        "annotate their outcomes before they have a success rate"
    )
