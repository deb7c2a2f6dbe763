"""The system under test: what the robot runs between an observation and an action.

It sees only `Observation`s (RGB-D, calibration, time), as a real robot would:
RGB-D proposals (`toolkit.perception`), I-MDETR's class, typed phrases and
boxes, and the few-shot matcher over a memory of named objects. Nothing here
reads the simulator.

Choices, following the paper (Sec. III-B, III-C) where it speaks:
- A target's object is the proposal its phrase's box came from
  (`TypedPhrase.proposal_index`); the skills grasp that proposal's mask.
- Roles: the object to pick comes from a `src` phrase, the place from a
  `dst` phrase, the most probable (I-MDETR's phrase score) when there are
  several. A `name` fills a role no typed phrase filled, by the role
  I-MDETR's role head gives it (`TypedPhrase.role`): one free role goes to
  the name most probably in it; two free roles go to the two names whose
  joint probability (product) is highest, so two names never share a role
  and "Юлий needs Ian" puts Ian on Юлий. The paper reads "src or name" for
  both roles, which gives one name both roles when the sentence holds two.
  Only a checkpoint without the role head falls back to text order (the
  object first), which reads a destination-first sentence the wrong way
  round.
- A name's object is the matcher's most matched proposal (the paper's
  rule, `match_rule = "most_matched"`); `"threshold"` instead stops with
  "not found" when the matcher's own threshold is not reached.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from toolkit.errors import MatcherError, PerceptionError
from toolkit.perception.crops import crop_object
from toolkit.perception.labels import proposal_labels
from toolkit.perception.observation import Observation
from toolkit.perception.proposals import Proposal, propose

if TYPE_CHECKING:
    from toolkit.matcher.matching import FewShotMatcher, MatchResult
    from toolkit.model.predict import IMDETR
    from toolkit.model.records import Prediction, TypedPhrase

Box = tuple[float, float, float, float]


@dataclass(frozen=True)
class Seen:
    """An observation and the object proposals found in it (largest first)."""

    observation: Observation
    proposals: tuple[Proposal, ...]

    @property
    def boxes(self) -> np.ndarray:
        """(N, 4) float32 pixel xyxy."""
        if not self.proposals:
            return np.zeros((0, 4), dtype=np.float32)
        return np.asarray([p.box_xyxy for p in self.proposals], dtype=np.float32)

    def labels(self) -> np.ndarray:
        """The label image the skills grasp from: proposal k is k + 1."""
        return proposal_labels(self.proposals, self.observation.depth_m.shape)


def perceive(observation: Observation) -> Seen:
    """RGB-D proposals of one observation (the table plane faces up in the world)."""
    obs = observation
    proposals = propose(obs.rgb, obs.depth_m, obs.intrinsics, world_from_camera=obs.world_from_camera)
    return Seen(obs, tuple(proposals))


@dataclass(frozen=True)
class Target:
    """The object chosen for one role.

    source: "imdetr" (the phrase's own box) or "matcher" (a name found among
    the proposals); proposal_index: into `Seen.proposals`, None when nothing
    was chosen; match: the matcher's result for a name, whose scores are
    those of `candidates` (the proposals that give a crop, in order).
    """

    role: str
    phrase: TypedPhrase | None
    source: str
    proposal_index: int | None
    box_xyxy: Box | None
    match: MatchResult | None = None
    candidates: tuple[int, ...] = ()


@dataclass(frozen=True)
class Plan:
    """What the system decided for one instruction; `problem` is "" when it can act."""

    prediction: Prediction
    src: Target | None
    dst: Target | None
    problem: str = ""


def assign_roles(phrases: Sequence[TypedPhrase]) -> dict[str, TypedPhrase | None]:
    """src / dst phrase of a pick-and-place reading (see the module docstring for the rule)."""

    def best(kind: str) -> TypedPhrase | None:
        return max((p for p in phrases if p.entity_type == kind), key=lambda p: p.score, default=None)

    roles = {"src": best("src"), "dst": best("dst")}
    names = sorted((p for p in phrases if p.entity_type == "name"), key=lambda p: p.start)
    free = [role for role in ("src", "dst") if roles[role] is None]
    if not names or not free:
        return roles
    if len(free) == 1:
        roles[free[0]] = max(names, key=lambda p: (role_probability(p, free[0]), p.score))
        return roles
    if any(p.role is None for p in names):  # a checkpoint without the role head: text order
        roles["src"], roles["dst"] = names[0], names[1] if len(names) > 1 else None
        return roles
    pairs = [(a, b) for a in names for b in names if a is not b]
    if not pairs:  # one name for two roles: it takes the role it is most probably in
        (only,) = names
        roles["dst" if role_probability(only, "dst") > 0.5 else "src"] = only
        return roles
    src, dst = max(pairs, key=lambda ab: role_probability(ab[0], "src") * role_probability(ab[1], "dst"))
    return {"src": src, "dst": dst}


def role_probability(phrase: TypedPhrase, role: str) -> float:
    """The role head's probability that a phrase plays `role` ("src" or "dst")."""
    if phrase.role is None:
        return 0.5
    return phrase.role_score if phrase.role == role else 1.0 - phrase.role_score


class System:
    """I-MDETR and (for names) the few-shot matcher, deciding on one observation at a time."""

    def __init__(
        self, imdetr: IMDETR, matcher: FewShotMatcher | None = None, *, match_rule: str = "most_matched"
    ) -> None:
        self.imdetr, self.matcher, self.match_rule = imdetr, matcher, match_rule

    def read(self, seen: Seen, text: str) -> Prediction:
        obs = seen.observation
        return self.imdetr.predict(obs.rgb, obs.depth_m, text, seen.boxes)

    def plan(self, seen: Seen, text: str) -> Plan:
        """Class, then the src and dst targets of a pick-and-place instruction."""
        prediction = self.read(seen, text)
        if prediction.instruction_class != "pick-and-place":
            return Plan(prediction, None, None, problem=f"read as {prediction.instruction_class}")
        roles = assign_roles(prediction.phrases)
        targets = {role: self._target(seen, role, phrase) for role, phrase in roles.items()}
        problems = [problem for target, problem in targets.values() if problem]
        return Plan(prediction, targets["src"][0], targets["dst"][0], problem="; ".join(problems))

    def _target(self, seen: Seen, role: str, phrase: TypedPhrase | None) -> tuple[Target | None, str]:
        if phrase is None:
            return None, f"no {role} phrase"
        if phrase.entity_type != "name":
            index = phrase.proposal_index
            if index is None:
                return Target(role, phrase, "imdetr", None, None), f"no box for the {role} phrase"
            return Target(role, phrase, "imdetr", index, seen.proposals[index].box_xyxy), ""
        if self.matcher is None:
            return Target(
                role, phrase, "matcher", None, None
            ), f"no memory to look up the name {phrase.text!r}"
        obs = seen.observation
        candidates = croppable(seen)
        try:
            match = self.matcher.find(
                phrase.text,
                obs.rgb,
                obs.depth_m,
                [seen.proposals[i] for i in candidates],
                intrinsics=obs.intrinsics,
            )
        except MatcherError as exc:
            return Target(role, phrase, "matcher", None, None), str(exc)
        if match.index is None:
            return Target(role, phrase, "matcher", None, None, match, candidates), "no proposals to match"
        if self.match_rule == "threshold" and not match.found:
            return (
                Target(role, phrase, "matcher", None, None, match, candidates),
                f"{phrase.text!r} not found (score {match.score:.2f} below the threshold)",
            )
        index = candidates[match.index]
        return Target(role, phrase, "matcher", index, seen.proposals[index].box_xyxy, match, candidates), ""


def croppable(seen: Seen) -> tuple[int, ...]:
    """The proposals the matcher can crop: a sliver a few pixels thick, or one without depth, has no
    appearance to compare and would stop the whole look-up."""
    obs = seen.observation
    out = []
    for i, proposal in enumerate(seen.proposals):
        try:
            crop_object(
                obs.rgb, obs.depth_m, proposal.box_xyxy, intrinsics=obs.intrinsics, mask=proposal.mask
            )
        except PerceptionError:
            continue
        out.append(i)
    return tuple(out)
