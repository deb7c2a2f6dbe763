"""The dataset's use of the instruction generator: contexts per view, view pairing, names.

Each instruction is paired with one view. A view is drawn per instruction
among those where something is visible, and the instruction is generated
from that view's context: its targets are then visible in the paired image
(at least `min_visible_fraction` of each shows), and view-relative words
("the cup on the left") are true of it.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping, Sequence
from functools import cache

import numpy as np

from toolkit.dataset.config import GeneratorOptions
from toolkit.errors import ConfigError, LanguageError
from toolkit.language.compose import SurfaceStyle
from toolkit.language.context import SceneContext, context_from_view
from toolkit.language.generator import GeneratorConfig, InstructionGenerator
from toolkit.language.names import NameBank
from toolkit.language.records import Instruction
from toolkit.sim.catalog import Catalog
from toolkit.sim.render import ViewFrame
from toolkit.sim.scene import SceneSpec

log = logging.getLogger(__name__)
NAME_BANK_SEED = 0


@cache
def name_bank(seed: int = NAME_BANK_SEED) -> NameBank:
    """The pool of names (built once per process: it takes faker about half a second)."""
    return NameBank(seed)


def generator_config(options: GeneratorOptions, **defaults: object) -> GeneratorConfig:
    """GeneratorConfig from `[generator]` options; ConfigError for unknown keys or bad values."""
    known = {f.name for f in dataclasses.fields(GeneratorConfig)}
    unknown = sorted(set(dict(options)) - known)
    if unknown:
        raise ConfigError(
            f"[generator]: unknown key(s) {', '.join(unknown)}; known keys: {', '.join(sorted(known))}"
        )
    values = {**defaults, **dict(options)}
    try:
        if isinstance(values.get("style"), Mapping):
            # A [generator.style] table in TOML holds SurfaceStyle's rates.
            values["style"] = SurfaceStyle(**values["style"])
        return GeneratorConfig(**values)  # type: ignore[arg-type]
    except (TypeError, ValueError, LanguageError) as exc:
        raise ConfigError(f"[generator]: {exc}") from exc


def validate_generator_options(options: GeneratorOptions) -> None:
    generator_config(options)


def build_generator(catalog: Catalog, options: GeneratorOptions, **defaults: object) -> InstructionGenerator:
    return InstructionGenerator(catalog, generator_config(options, **defaults), names=name_bank())


def view_contexts(
    spec: SceneSpec, frames: Sequence[ViewFrame], *, scene_id: str, min_visible_fraction: float
) -> dict[str, SceneContext]:
    return {
        f.view: context_from_view(spec, f, scene_id=scene_id, min_visible_fraction=min_visible_fraction)
        for f in frames
    }


def usable_views(contexts: dict[str, SceneContext]) -> list[str]:
    return [view for view, context in contexts.items() if context.visible]


def pair_instructions(
    generator: InstructionGenerator,
    spec: SceneSpec,
    frames: Sequence[ViewFrame],
    rng: np.random.Generator,
    *,
    n: int,
    scene_id: str,
    min_visible_fraction: float,
) -> list[Instruction]:
    """`n` generated instructions for a scene, each stamped with its scene id and paired view."""
    contexts = view_contexts(spec, frames, scene_id=scene_id, min_visible_fraction=min_visible_fraction)
    views = usable_views(contexts)
    if not views:
        log.warning("scene %s: no object is visible in any view; it gets no instructions", scene_id)
        return []
    draws = rng.integers(len(views), size=n)
    out: list[Instruction] = []
    for k, view in enumerate(views):
        count = int(np.count_nonzero(draws == k))
        if count:
            made = generator.generate(contexts[view], rng, count)
            out.extend(dataclasses.replace(i, scene_id=scene_id, view=view) for i in made)
    return [out[int(i)] for i in rng.permutation(len(out))]


def target_indices(instruction: Instruction) -> tuple[int, ...]:
    """The scene objects an instruction is about (src, dst, the object being named)."""
    found = [
        instruction.src_index,
        instruction.dst_index,
        instruction.named_index,
        *(s.object_index for s in instruction.spans),
    ]
    return tuple(sorted({i for i in found if i is not None}))
