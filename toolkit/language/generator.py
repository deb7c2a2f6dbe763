"""The instruction generator: naming, pick-and-place and negative instructions for one scene view.

Targets are visible objects only; src must be graspable, dst another object
on which it can rest (`toolkit.sim.support`: inside a container, on a
carrier or on a top its footprint fits), as a person would ask, except for a
stress share (`stress_share`) of awkward destinations it does not fit,
marked `placement = "awkward"` so that they are reported apart. Referring expressions are
the least detailed unique ones (`references.choose_reference`); names come
from a `NameBank`, one per object, unique within the scene. Ambiguous
instructions are made on purpose at `ambiguous_rate`, and their label is
always the computed one (`ambiguity.label_reference`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from toolkit.errors import ConfigError, LanguageError
from toolkit.language.ambiguity import AMBIGUOUS_LABELS, ambiguous_reference, combine_labels, label_reference
from toolkit.language.compose import Slot, SurfaceStyle, compose, render_reference
from toolkit.language.context import SceneContext
from toolkit.language.names import NameBank
from toolkit.language.negatives import NegativeMaker
from toolkit.language.records import AMBIGUITY_LABELS, Instruction
from toolkit.language.references import Reference, choose_reference
from toolkit.language.rename import rename
from toolkit.language.templates import (
    SELECTABLE_SPLITS,
    Template,
    TemplateSet,
    default_templates,
    load_templates,
)
from toolkit.sim.catalog import Catalog
from toolkit.sim.support import SupportTable

# Which span carries a deliberate ambiguity: mostly the object to pick.
_AMBIGUOUS_SRC_SHARE = 0.7
_PAIR_ATTEMPTS = 8
# Awkward destinations (the source does not fit them) kept on purpose, reported apart.
STRESS_SHARE = 0.05


@dataclass(frozen=True)
class GeneratorConfig:
    """Mix of instruction kinds and surface variation; every rate is a probability in [0, 1].

    `split` selects templates: "train", "eval" (held-out phrasing) or "all".
    `name_rate`: share of pick-and-place instructions that use names instead
    of expressions. `ambiguous_rate`: share made ambiguous on purpose, of
    which `incorrect_share` are incorrect_reference (the rest
    multiple_candidates). `spatial_rate`: share of references that use a
    spatial relation by choice; `overspecify_rate`: share that use one detail
    level more than needed; `stress_share`: share of pick-and-place
    instructions whose destination the source does not fit (where the view
    has one; `placement = "awkward"`). `extra_templates`: a TOML file of more
    templates, in the shipped `templates.toml`'s format, that join the shipped
    ones (relative to the working directory; "" for none).
    """

    split: str = "train"
    naming_rate: float = 0.2
    negative_rate: float = 0.1
    name_rate: float = 0.2
    ambiguous_rate: float = 0.1
    incorrect_share: float = 0.45
    spatial_rate: float = 0.1
    overspecify_rate: float = 0.15
    stress_share: float = STRESS_SHARE
    style: SurfaceStyle = dataclasses.field(default_factory=SurfaceStyle)
    extra_templates: str = ""

    def __post_init__(self) -> None:
        if self.split not in SELECTABLE_SPLITS:
            raise ConfigError(f"generator split must be one of {SELECTABLE_SPLITS}, got {self.split!r}")
        rates = {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if f.name.endswith(("_rate", "_share"))
        }
        rates.update({f"style.{k}": v for k, v in dataclasses.asdict(self.style).items()})
        for key, value in rates.items():
            if not 0.0 <= float(value) <= 1.0:
                raise ConfigError(f"generator {key} must be in [0, 1], got {value}")
        if self.extra_templates:
            try:
                self.templates()
            except LanguageError as exc:
                raise ConfigError(f"generator extra_templates: {exc}") from exc
        if self.naming_rate + self.negative_rate > 1.0:
            raise ConfigError(
                f"naming_rate + negative_rate must be <= 1, got {self.naming_rate + self.negative_rate}"
            )

    def templates(self) -> TemplateSet:
        """The shipped templates, joined by `extra_templates` when set."""
        shipped = default_templates()
        if not self.extra_templates:
            return shipped
        return shipped.joined(load_templates(Path(self.extra_templates)))


class InstructionGenerator:
    """Generates instructions about a `SceneContext`; all randomness comes from the rng passed in."""

    def __init__(
        self,
        catalog: Catalog,
        config: GeneratorConfig,
        *,
        names: NameBank,
        templates: TemplateSet | None = None,
    ) -> None:
        self.catalog = catalog
        self.config = config
        self.names = names
        self.templates = templates or config.templates()
        self.supports = SupportTable.of(catalog)
        self._negatives = NegativeMaker(
            catalog, self.supports, self.templates, config.split, config.style, self._reference
        )

    # ------------------------------------------------------------------ public API
    def generate(self, context: SceneContext, rng: np.random.Generator, n: int) -> list[Instruction]:
        """`n` instructions of mixed classes (config rates); names are fixed per object for the call."""
        context.require_visible()
        if n < 0:
            raise LanguageError(f"cannot generate a negative number of instructions ({n})")
        assigned = self.assign_names(context, rng)
        return [self._one(context, rng, assigned) for _ in range(n)]

    def assign_names(self, context: SceneContext, rng: np.random.Generator) -> dict[int, str]:
        """One distinct name per visible object of the scene."""
        visible = context.require_visible()
        picks = self.names.sample(rng, len(visible))
        return {o.index: name for o, name in zip(visible, picks, strict=True)}

    def pick_and_place(
        self,
        context: SceneContext,
        rng: np.random.Generator,
        *,
        src: int | None = None,
        dst: int | None = None,
        ambiguity: str | None = None,
        stress: bool | None = None,
    ) -> Instruction:
        """A pick-and-place instruction about visible objects (chosen at random unless given).

        `ambiguity` forces a label; `stress` forces an awkward destination (True) or one the
        source fits (False); None draws it at `stress_share`. LanguageError when the scene
        cannot give what was forced.
        """
        if ambiguity is not None and ambiguity not in AMBIGUITY_LABELS:
            raise LanguageError(f"ambiguity must be one of {AMBIGUITY_LABELS}, got {ambiguity!r}")
        src_i, dst_i, refs = self._referable_pair(context, rng, src, dst, stress)
        wanted = ambiguity if ambiguity is not None else self._sample_ambiguity(rng)
        indices = {"src": src_i, "dst": dst_i}
        ambiguous_role: str | None = None
        if wanted in AMBIGUOUS_LABELS:
            first = "src" if rng.random() < _AMBIGUOUS_SRC_SHARE else "dst"
            for role in (first, "dst" if first == "src" else "src"):
                other = "dst" if role == "src" else "src"
                made = ambiguous_reference(
                    wanted, indices[role], context, self.catalog, rng, avoid=(indices[other],)
                )
                if made is not None:
                    refs[role] = made
                    ambiguous_role = role
                    break
            if ambiguous_role is None and ambiguity is not None:
                raise LanguageError(f"scene {context.scene_id!r} allows no {ambiguity} reference here")
        src_id, dst_id = context.object(src_i).catalog_id, context.object(dst_i).catalog_id
        inside = self.supports.preposition(dst_id) == "in"
        extra = {"prep": "in" if inside else "on", "prep_to": "into" if inside else "onto"}
        template = self._template("pick-and-place", rng)
        slots = [self._slot(role, refs[role], indices[role], context, rng) for role in ("src", "dst")]
        composed = compose(template, slots, rng, style=self.config.style, extra=extra)
        return Instruction(
            text=composed.text,
            instruction_class="pick-and-place",
            spans=composed.spans,
            ambiguity=combine_labels(composed.labels),
            src_index=src_i,
            dst_index=dst_i,
            template_id=template.id,
            scene_id=context.scene_id,
            view=context.view,
            placement=self.supports.placement(src_id, dst_id) or "awkward",
            meta={
                "references": composed.references,
                "span_labels": composed.labels,
                "requested_ambiguity": wanted,
                "ambiguous_role": ambiguous_role,
            },
        )

    def naming(
        self, context: SceneContext, rng: np.random.Generator, *, target: int, name: str
    ) -> Instruction:
        """A naming-object instruction giving `name` to the visible object `target`."""
        self._require_target(context, target, role="object to name")
        if not name.strip():
            raise LanguageError("cannot name an object with an empty name")
        ref = self._reference(target, context, rng)
        template = self._template("naming-object", rng)
        slots = [
            self._slot("object", ref, target, context, rng, deictic=True),
            Slot("name", name, "name", None, ()),
        ]
        composed = compose(template, slots, rng, style=self.config.style)
        return Instruction(
            text=composed.text,
            instruction_class="naming-object",
            spans=composed.spans,
            ambiguity=combine_labels(composed.labels),
            named_index=target,
            name=name,
            template_id=template.id,
            scene_id=context.scene_id,
            view=context.view,
            meta={"references": composed.references, "span_labels": composed.labels},
        )

    def negative(self, context: SceneContext, rng: np.random.Generator) -> Instruction:
        """An instruction-not-supported instruction (see negatives.py for the kinds)."""
        return self._negatives.make(context, rng)

    # ------------------------------------------------------------------ internals
    def _one(self, context: SceneContext, rng: np.random.Generator, assigned: dict[int, str]) -> Instruction:
        naming, negative = self.config.naming_rate, self.config.negative_rate
        u = rng.random()
        if not self._can_pick_and_place(context):
            # No pick-and-place possible (one object, nothing graspable): keep naming:negative as configured.
            u = u * (naming + negative) if naming + negative > 0 else 1.0
        if u < naming:
            target = context.visible[int(rng.integers(len(context.visible)))].index
            return self.naming(context, rng, target=target, name=assigned[target])
        if u < naming + negative or not self._can_pick_and_place(context):
            return self.negative(context, rng)
        instruction = self.pick_and_place(context, rng)
        if rng.random() < self.config.name_rate:
            instruction = self._with_names(instruction, assigned, rng)
        return instruction

    def _with_names(
        self, instruction: Instruction, assigned: dict[int, str], rng: np.random.Generator
    ) -> Instruction:
        labels = instruction.meta.get("span_labels", [])
        spans = instruction.spans
        # Keep a deliberate ambiguity: rename only spans that are unambiguous already.
        clean = [
            s
            for s, lab in zip(spans, labels, strict=True)
            if lab == "unambiguous" and s.object_index is not None
        ]
        if not clean:
            return instruction
        u = rng.random()
        chosen = clean if u < 0.25 else [clean[int(rng.integers(len(clean)))]]
        return rename(
            instruction,
            {
                s.object_index: assigned[s.object_index]
                for s in chosen
                if s.object_index is not None and s.object_index in assigned
            },
        )

    def _can_pick_and_place(self, context: SceneContext) -> bool:
        visible = context.visible
        return len(visible) >= 2 and any(self.catalog[o.catalog_id].graspable for o in visible)

    def choose_pair(
        self,
        context: SceneContext,
        rng: np.random.Generator,
        *,
        src: int | None = None,
        dst: int | None = None,
        stress: bool | None = None,
    ) -> tuple[int, int]:
        """A (src, dst) pair of visible objects: src graspable, dst one that src can rest on
        (`SupportTable.placement`), or with `stress` one it does not fit; see `pick_and_place`."""
        visible = context.require_visible()
        if src is not None:
            self._require_target(context, src, role="src")
            if not self.catalog[context.object(src).catalog_id].graspable:
                raise LanguageError(f"src object {src} ({context.object(src).catalog_id}) is not graspable")
        if dst is not None:
            self._require_target(context, dst, role="dst")
        if src is not None and src == dst:
            raise LanguageError(f"src and dst must be different objects, both are {src}")
        where = f"scene {context.scene_id!r} view {context.view!r}"
        sources = (
            [src]
            if src is not None
            else [o.index for o in visible if self.catalog[o.catalog_id].graspable and o.index != dst]
        )
        if not sources:
            raise LanguageError(f"{where} has no visible graspable object")
        if len(visible) < 2:
            raise LanguageError(f"{where} has no visible object to place onto besides {sources[0]}")
        wanted_stress = rng.random() < self.config.stress_share if stress is None else stress
        pairs = self._pairs(context, sources, dst, awkward=wanted_stress)
        if not pairs and stress is None:
            # What the view allows: an awkward pair where nothing fits, a fitting one where all do.
            pairs = self._pairs(context, sources, dst, awkward=not wanted_stress)
        if not pairs:
            kind = "an awkward" if wanted_stress else "a fitting"
            raise LanguageError(f"{where} has no visible pair with {kind} destination")
        # Sources first, then their destinations: a source with one place is as likely as one with many.
        chosen_src = sorted(pairs)[int(rng.integers(len(pairs)))]
        options = pairs[chosen_src]
        return chosen_src, options[int(rng.integers(len(options)))]

    def _pairs(
        self, context: SceneContext, sources: list[int], dst: int | None, *, awkward: bool
    ) -> dict[int, list[int]]:
        """Per source, the visible destinations it fits (or, `awkward`, does not fit)."""
        out: dict[int, list[int]] = {}
        for s in sources:
            src_id = context.object(s).catalog_id
            options = [
                o.index
                for o in context.visible
                if o.index != s
                and (dst is None or o.index == dst)
                and bool(self.supports.placement(src_id, o.catalog_id)) != awkward
            ]
            if options:
                out[s] = options
        return out

    def _require_target(self, context: SceneContext, index: int, *, role: str) -> None:
        context.require_visible()
        if not context.object(index).visible:
            raise LanguageError(f"{role} object {index} is not visible in view {context.view!r}")

    def _referable_pair(
        self,
        context: SceneContext,
        rng: np.random.Generator,
        src: int | None,
        dst: int | None,
        stress: bool | None,
    ) -> tuple[int, int, dict[str, Reference]]:
        """A (src, dst) pair with unique references; sampled objects that nothing identifies are redrawn."""
        failure: LanguageError | None = None
        for _ in range(_PAIR_ATTEMPTS):
            src_i, dst_i = self.choose_pair(context, rng, src=src, dst=dst, stress=stress)
            try:
                refs = {
                    "src": self._reference(src_i, context, rng),
                    "dst": self._reference(dst_i, context, rng),
                }
            except LanguageError as exc:
                if src is not None and dst is not None:
                    raise
                failure = exc
                continue
            return src_i, dst_i, refs
        raise LanguageError(f"no referable src/dst pair after {_PAIR_ATTEMPTS} draws: {failure}")

    def _sample_ambiguity(self, rng: np.random.Generator) -> str:
        if rng.random() >= self.config.ambiguous_rate:
            return "unambiguous"
        return "incorrect_reference" if rng.random() < self.config.incorrect_share else "multiple_candidates"

    def _reference(self, target: int, context: SceneContext, rng: np.random.Generator) -> Reference:
        return choose_reference(
            target,
            context,
            self.catalog,
            rng,
            spatial_rate=self.config.spatial_rate,
            overspecify_rate=self.config.overspecify_rate,
        )

    def _slot(
        self,
        role: str,
        ref: Reference,
        index: int,
        context: SceneContext,
        rng: np.random.Generator,
        *,
        deictic: bool = False,
    ) -> Slot:
        label, fits = label_reference(ref, index, context, catalog=self.catalog)
        entity = "object_to_be_named" if role == "object" else role
        return Slot(
            role,
            render_reference(ref, rng, style=self.config.style, deictic=deictic),
            entity,
            index,
            fits,
            ref.to_dict(),
            label,
        )

    def _template(self, instruction_class: str, rng: np.random.Generator) -> Template:
        options = self.templates.select(instruction_class, self.config.split)
        return options[int(rng.integers(len(options)))]
