"""Negative instructions, all of class `instruction-not-supported`.

Kinds (the paper, Appendix A): a pick-and-place request about an object that
is not in the scene ("nonexistent"), a request the robot cannot carry out
("non_executable": "balance the notebook on the bottle", "pick up all the
cans", "put the mug in the refrigerator", two objects at once), a scene
description ("there are three bottles on the table") and a random sentence.

Span choice: phrases that refer to a scene object keep their src/dst type
and object (src2 is typed src), so a model still learns to ground them; a
phrase for an object that is not there is typed as its role with
object_index None and no candidates. Descriptions and random sentences have
no spans. `meta["kind"]` says which kind an instruction is. Ambiguity is
"unambiguous" for all of them (see ambiguity.py).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from toolkit.errors import LanguageError
from toolkit.language.compose import Slot, SurfaceStyle, compose, count_phrase, pluralise, render_reference
from toolkit.language.context import SceneContext
from toolkit.language.records import Instruction
from toolkit.language.references import Reference, candidates, fitting, plain, usable_expressions
from toolkit.language.templates import Template, TemplateSet
from toolkit.sim.catalog import Catalog, Expression
from toolkit.sim.support import SupportTable

NEGATIVE_MIX = (("nonexistent", 0.35), ("non_executable", 0.3), ("description", 0.2), ("random", 0.15))
FAKER_SENTENCE_SHARE = 0.35
_IDENTITY_KEYS = frozenset({"category", "kind", "animal", "content"})

ReferenceFn = Callable[[int, SceneContext, np.random.Generator], Reference]


class NegativeMaker:
    """Builds negative instructions from templates of one split."""

    def __init__(
        self,
        catalog: Catalog,
        supports: SupportTable,
        templates: TemplateSet,
        split: str,
        style: SurfaceStyle,
        reference: ReferenceFn,
    ) -> None:
        self.catalog = catalog
        self.supports = supports
        self.templates = templates
        self.split = split
        self.style = style
        self.reference = reference
        self._faker: object | None = None

    def make(
        self, context: SceneContext, rng: np.random.Generator, *, kind: str | None = None
    ) -> Instruction:
        """One negative instruction; `kind` forces one of NEGATIVE_MIX's kinds."""
        context.require_visible()
        kinds = [k for k, _ in NEGATIVE_MIX]
        if kind is None:
            weights = np.array([w for _, w in NEGATIVE_MIX])
            kind = kinds[int(rng.choice(len(kinds), p=weights / weights.sum()))]
        if kind not in kinds:
            raise LanguageError(f"negative kind must be one of {kinds}, got {kind!r}")
        maker = {
            "nonexistent": self._nonexistent,
            "non_executable": self._non_executable,
            "description": self._description,
            "random": self._random,
        }[kind]
        return maker(context, rng)

    # ---------------------------------------------------------------- kinds
    def _nonexistent(self, context: SceneContext, rng: np.random.Generator) -> Instruction:
        visible = context.visible
        graspable = [o.index for o in visible if self.catalog[o.catalog_id].graspable]
        missing_role = "dst" if graspable and rng.random() < 0.3 else "src"
        phantom = self._phantom(context, rng)
        if phantom is None:
            return self._random(context, rng)
        phantom_ref, phantom_receptacle = phantom
        real_pool = graspable if missing_role == "dst" else [o.index for o in visible]
        real = real_pool[int(rng.integers(len(real_pool)))]
        real_ref = self.reference(real, context, rng)
        real_role = "src" if missing_role == "dst" else "dst"
        receptacle = (
            phantom_receptacle
            if missing_role == "dst"
            else self.supports.receptacle(context.object(real).catalog_id)
        )
        slots = [
            Slot(
                missing_role,
                render_reference(phantom_ref, rng, style=self.style),
                missing_role,
                None,
                (),
                phantom_ref.to_dict(),
            ),
            self._real_slot(real_role, real_ref, real, context, rng),
        ]
        template = self._pick(self.templates.select("pick-and-place", self.split), rng)
        return self._build(template, slots, context, rng, "nonexistent", _preps(receptacle))

    def _non_executable(self, context: SceneContext, rng: np.random.Generator) -> Instruction:
        visible = [o.index for o in context.visible]
        options = [
            t
            for t in self.templates.select("instruction-not-supported", self.split, kind="non_executable")
            if len(visible) >= 1 + len(t.placeholders & {"dst", "src2"})
        ]
        template = self._pick(options, rng)
        graspable = [k for k in visible if self.catalog[context.object(k).catalog_id].graspable]
        order = [int(k) for k in rng.permutation(graspable or visible)]
        order += [int(k) for k in rng.permutation(visible) if int(k) not in order]
        src, rest = order[0], order[1:]
        roles = {"src": src}
        if "dst" in template.placeholders:
            roles["dst"] = rest.pop(0)
        if "src2" in template.placeholders:
            roles["src2"] = rest.pop(0)
        slots = [
            self._real_slot(
                role,
                self.reference(k, context, rng),
                k,
                context,
                rng,
                entity="src" if role == "src2" else role,
            )
            for role, k in roles.items()
            if role in template.placeholders
        ]
        category = self.catalog[context.object(int(rng.choice(visible))).catalog_id].category
        dst_receptacle = (
            self.supports.receptacle(context.object(roles["dst"]).catalog_id) if "dst" in roles else ""
        )
        extra = {"plural": pluralise(category), **_preps(dst_receptacle)}
        return self._build(template, slots, context, rng, "non_executable", extra)

    def _description(self, context: SceneContext, rng: np.random.Generator) -> Instruction:
        template = self._pick(
            self.templates.select("instruction-not-supported", self.split, kind="description"), rng
        )
        subject = context.visible[int(rng.integers(len(context.visible)))]
        obj = self.catalog[subject.catalog_id]
        count = sum(1 for o in context.objects if self.catalog[o.catalog_id].category == obj.category)
        count_noun, be = count_phrase(count, obj.category, rng)
        ref = self.reference(subject.index, context, rng)
        extra = {
            "count_noun": count_noun,
            "be": be,
            "color": obj.main_color,
            "object": render_reference(ref, rng, style=self.style),
        }
        return self._build(template, [], context, rng, "description", extra)

    def _random(self, context: SceneContext, rng: np.random.Generator) -> Instruction:
        if rng.random() < FAKER_SENTENCE_SHARE:
            text = self._faker_sentence(rng)
            return Instruction(
                text=text,
                instruction_class="instruction-not-supported",
                spans=(),
                template_id="rn-faker",
                scene_id=context.scene_id,
                view=context.view,
                meta={"kind": "random", "references": [], "span_labels": []},
            )
        template = self._pick(
            self.templates.select("instruction-not-supported", self.split, kind="random"), rng
        )
        return self._build(template, [], context, rng, "random", {})

    # ---------------------------------------------------------------- helpers
    def _phantom(self, context: SceneContext, rng: np.random.Generator) -> tuple[Reference, str] | None:
        """An expression of a catalog object absent from the scene that fits no scene object."""
        present = {o.catalog_id for o in context.objects}
        absent = [o for o in self.catalog if o.id not in present]
        order = rng.permutation(len(absent))
        for k in order[:12]:
            obj = absent[int(k)]
            pool: list[Expression] = [
                e
                for e in usable_expressions(obj)
                if {key for key, _ in e.attributes} & _IDENTITY_KEYS and not fitting(e, context, self.catalog)
            ]
            if pool:
                return plain(pool[int(rng.integers(len(pool)))]), self.supports.receptacle(obj.id)
        return None

    def _real_slot(
        self,
        role: str,
        ref: Reference,
        index: int,
        context: SceneContext,
        rng: np.random.Generator,
        *,
        entity: str | None = None,
    ) -> Slot:
        fits = candidates(ref, context, self.catalog)
        return Slot(
            role, render_reference(ref, rng, style=self.style), entity or role, index, fits, ref.to_dict()
        )

    def _build(
        self,
        template: Template,
        slots: list[Slot],
        context: SceneContext,
        rng: np.random.Generator,
        kind: str,
        extra: dict[str, str],
    ) -> Instruction:
        composed = compose(template, slots, rng, style=self.style, extra=extra)
        return Instruction(
            text=composed.text,
            instruction_class="instruction-not-supported",
            spans=composed.spans,
            template_id=template.id,
            scene_id=context.scene_id,
            view=context.view,
            meta={"kind": kind, "references": composed.references, "span_labels": composed.labels},
        )

    def _faker_sentence(self, rng: np.random.Generator) -> str:
        from faker import Faker

        if self._faker is None:
            self._faker = Faker("en_US")
        fake = self._faker
        assert isinstance(fake, Faker)
        fake.seed_instance(int(rng.integers(2**31)))
        return str(fake.sentence(nb_words=int(rng.integers(4, 10))))

    @staticmethod
    def _pick(options: tuple[Template, ...] | list[Template], rng: np.random.Generator) -> Template:
        if not options:
            raise LanguageError("no template fits this scene")
        return options[int(rng.integers(len(options)))]


def _preps(receptacle: str) -> dict[str, str]:
    inside = receptacle == "in"
    return {"prep": "in" if inside else "on", "prep_to": "into" if inside else "onto"}
