"""`nametk sim ...`: look at the world (scenes, views) from the command line."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from toolkit.errors import SceneError

ObjectIds = Annotated[
    list[str] | None,
    typer.Option("--include", "-i", help="Catalog ids that must be in the scene (repeatable)."),
]


def scene(
    out: Annotated[Path, typer.Option("--out", "-o", help="Directory to write the scene into.")],
    seed: Annotated[int, typer.Option(help="Scene seed: the same seed gives the same scene.")] = 0,
    objects: Annotated[int | None, typer.Option(help="Number of objects (default: 1-10 at random).")] = None,
    include: ObjectIds = None,
    robot: Annotated[bool, typer.Option(help="Put the Panda in the world.")] = True,
) -> None:
    """Sample a settled scene and write its 4 views (RGB, depth, segmentation, boxes) and a contact sheet.

    Example: nametk sim scene --seed 3 --objects 7 --out out/scene3
    """
    from toolkit.sim.catalog import default_catalog
    from toolkit.sim.export import write_scene
    from toolkit.sim.render import SceneRenderer
    from toolkit.sim.scene import rebuild, sample_scene

    if objects is not None and objects < 1:
        raise SceneError(f"--objects must be at least 1, got {objects}")
    catalog = default_catalog()
    spec = sample_scene(
        seed, catalog, n_objects=objects, include=include or (), with_robot=robot, scene_id=f"seed{seed}"
    )
    with SceneRenderer(rebuild(spec, catalog)) as renderer:
        frames = renderer.render_views()
    files = write_scene(out, spec, frames)
    typer.echo(f"scene seed {seed}: {len(spec.objects)} objects: {', '.join(spec.catalog_ids)}")
    for frame in frames:
        seen = ", ".join(f"{b.catalog_id}({b.visible_fraction:.0%})" for b in frame.boxes)
        typer.echo(f"  {frame.view:>5}: {seen}")
    typer.echo(f"wrote {len(files)} files to {out} (see {out / 'contact_sheet.png'})")


def catalog(
    category: Annotated[str | None, typer.Option(help="Only objects of this category.")] = None,
    expressions: Annotated[bool, typer.Option(help="Also list each object's referring expressions.")] = False,
) -> None:
    """List the object catalog: ids, kinds, categories, affordances.

    Example: nametk sim catalog --category bottle --expressions
    """
    from toolkit.sim.catalog import default_catalog
    from toolkit.sim.support import default_supports

    shown = [o for o in default_catalog() if category in (None, o.category)]
    if not shown:
        raise SceneError(f"no catalog object has category {category!r}")
    supports = default_supports()
    for obj in shown:
        support = supports.support(obj.id)
        affordance = ("graspable" if obj.graspable else "fixed") + (
            ""
            if support is None
            else f", {support.kind} {support.size_xy_m[0] * 100:.0f}x{support.size_xy_m[1] * 100:.0f} cm"
            f" at {support.height_m * 100:.1f} cm"
        )
        typer.echo(f"{obj.id:<24} {obj.kind:<24} {obj.category:<14} {affordance}")
        if expressions:
            for expr in obj.expressions:
                typer.echo(f"    [{expr.detail}] {expr.text}")
