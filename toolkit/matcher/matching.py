"""Few-shot matching: find a named object among a scene's proposals.

Scoring follows the paper's Appendix B: embeddings of the memorised views and
of every proposal's crop go into an SVM that tells the named object's class
from the rest. For candidate i, a linear SVM is trained with the memorised
views as positives and the scene's *other* proposals (j != i), plus the views
of the other named objects in the memory, as negatives; candidate i's score
is its signed distance to that SVM's boundary. Leaving the candidate out of
its own training set keeps the true object from being taught as a negative.
The `cosine` scorer (the training-free baseline's) scores a candidate by its
highest cosine similarity to a memorised view.

The `+colour` scorers (`svm+colour`, `cosine+colour`) subtract from each
score `colour_weight` times the candidate's distance to the nearest
memorised view in table-relative colour (colour.py): the colour left visible
when the object is partly hidden, with the lamp divided out. That is what
tells the named object from a twin of its shape in a nearby colour, which a
64x64 crop's embedding blurs. The weights (COLOUR_WEIGHTS, in each scorer's
units) are the middle of the range that gave the same accuracy on the hard
tier's development seeds (950M and 940M, bench_matcher), not its best point.
`cosine+colour` is the default: the best on the hard tier's held-out seeds
and no worse on the paper protocol's trials (the matcher's model card); the
paper's SVM is `scorer="svm"`.

A result is "found" when the best candidate's embedding score (the SVM's or
the cosine's, before any colour term) reaches `threshold` (SVM) or
`cosine_threshold` (cosine) and its cosine similarity reaches
`cosine_threshold` (the latter rejects scenes without the object, where the
SVM ranks only strangers). The colour term only chooses among the
candidates, so the thresholds calibrated for the embedding hold for all four
scorers.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from toolkit.errors import MatcherError
from toolkit.matcher.colour import colour_distance, scene_signatures, view_signatures
from toolkit.matcher.memory import MemorisedView, ObjectMemory
from toolkit.perception.crops import ObjectCrop, crop_object
from toolkit.perception.proposals import Proposal
from toolkit.sim.cameras import Intrinsics

if TYPE_CHECKING:
    from toolkit.matcher.embedders import Embedder

log = logging.getLogger(__name__)

SCORERS = ("svm", "cosine", "svm+colour", "cosine+colour")
COLOUR_WEIGHTS = {"svm": 2.0, "cosine": 0.8}
MAX_OTHER_NEGATIVES = 32


@dataclass(frozen=True)
class MatchConfig:
    """scorer: one of SCORERS; svm_c: LinearSVC C; thresholds for "found" (see module docstring);
    colour_weight: the `+colour` scorers' weight (None: COLOUR_WEIGHTS of the base scorer)."""

    scorer: str = "cosine+colour"
    svm_c: float = 1.0
    threshold: float = -0.2
    cosine_threshold: float = 0.5
    colour_weight: float | None = None

    def __post_init__(self) -> None:
        if self.scorer not in SCORERS:
            raise MatcherError(f"unknown scorer {self.scorer!r}; choose one of {', '.join(SCORERS)}")
        if self.svm_c <= 0:
            raise MatcherError(f"svm_c must be > 0, got {self.svm_c}")
        if self.colour_weight is not None and self.colour_weight < 0:
            raise MatcherError(f"colour_weight must be >= 0, got {self.colour_weight}")

    @property
    def base(self) -> str:
        """The embedding scorer: svm or cosine."""
        return self.scorer.split("+")[0]

    @property
    def colour(self) -> float:
        """The weight of the colour distance in the score (0 for the scorers without colour)."""
        if not self.scorer.endswith("+colour"):
            return 0.0
        return COLOUR_WEIGHTS[self.base] if self.colour_weight is None else self.colour_weight


@dataclass(frozen=True)
class MatchResult:
    """The outcome of one query.

    found: the best candidate passed the thresholds; index: its position in
    the proposals given (also set when not found, for inspection);
    box_xyxy: its box (pixels) when found, else None; score: the best
    candidate's score; margin: best minus runner-up score (inf with a single
    candidate); scores: every candidate's score, in proposal order;
    similarity: the best candidate's highest cosine similarity to a view.
    """

    name: str
    found: bool
    index: int | None
    box_xyxy: tuple[float, float, float, float] | None
    score: float
    margin: float
    scores: tuple[float, ...]
    similarity: float


class FewShotMatcher:
    """Memorises named objects and finds them again; it does not own `memory` (the caller closes it)."""

    def __init__(self, embedder: Embedder, memory: ObjectMemory, *,
                 config: MatchConfig = MatchConfig()) -> None:
        self.embedder, self.memory, self.config = embedder, memory, config
        self._signatures: dict[tuple[int, ...], np.ndarray] = {}

    def memorise(
        self,
        name: str,
        rgb: np.ndarray,
        depth_m: np.ndarray,
        box_xyxy: Sequence[float],
        *,
        intrinsics: Intrinsics,
        mask: np.ndarray | None = None,
        metadata: dict[str, Any] | None = None,
        captured_ns: int | None = None,
    ) -> MemorisedView:
        """Store one view of the object in `box_xyxy` (pixel xyxy) under `name`.

        MatcherError for an empty crop (a box with no pixels or no depth).
        """
        crop = crop_object(rgb, depth_m, box_xyxy, intrinsics=intrinsics, mask=mask)
        embedding = self.embedder.embed([crop])[0]
        return self.memory.add_view(name, crop, embedding=embedding, model_id=self.embedder.model_id,
                                    captured_ns=captured_ns, metadata=metadata)

    def find(
        self,
        name: str,
        rgb: np.ndarray,
        depth_m: np.ndarray,
        proposals: Sequence[Proposal] | np.ndarray,
        *,
        intrinsics: Intrinsics,
    ) -> MatchResult:
        """Score every proposal (Proposals, or an (N, 4) array of pixel xyxy boxes) against `name`.

        MatcherError if `name` is not in the memory or a proposal's crop is empty.
        """
        views = self._views(name)  # first: an unknown name costs no embedding
        crops = [_crop(rgb, depth_m, p, intrinsics) for p in _as_list(proposals)]
        if not crops:
            return self._match(name, views, np.zeros((0, 1), np.float32), [], None)
        colours = scene_signatures(crops) if self.config.colour else None
        return self._match(name, views, self.embedder.embed(crops), [c.box_xyxy for c in crops], colours)

    def match_embeddings(
        self,
        name: str,
        candidates: np.ndarray,
        boxes: Sequence[tuple[float, float, float, float]],
        *,
        colours: np.ndarray | None = None,
    ) -> MatchResult:
        """`find` on candidates already embedded by this matcher's embedder: (N, D) rows, N boxes.

        The `+colour` scorers also need `colours`: the candidates' `colour.scene_signatures` (N, 3).
        """
        return self._match(name, self._views(name), candidates, boxes, colours)

    def _match(self, name: str, views: Sequence[MemorisedView], candidates: np.ndarray,
               boxes: Sequence[tuple[float, float, float, float]], colours: np.ndarray | None) -> MatchResult:
        if len(candidates) == 0:
            return MatchResult(name=name, found=False, index=None, box_xyxy=None, score=float("-inf"),
                               margin=0.0, scores=(), similarity=float("-inf"))
        positives = _embeddings_of(views)
        embedding_scores = self._scores(name, positives, candidates)
        scores = embedding_scores - self._colour_term(views, colours, len(candidates))
        similarity = (candidates @ positives.T).max(axis=1)
        order = np.argsort(-scores, kind="stable")
        best = int(order[0])
        margin = float(scores[best] - scores[order[1]]) if len(order) > 1 else float("inf")
        threshold = self.config.threshold if self.config.base == "svm" else self.config.cosine_threshold
        found = bool(embedding_scores[best] >= threshold and similarity[best] >= self.config.cosine_threshold)
        return MatchResult(name=name, found=found, index=best, box_xyxy=boxes[best] if found else None,
                           score=float(scores[best]), margin=margin,
                           scores=tuple(float(s) for s in scores), similarity=float(similarity[best]))

    def _colour_term(self, views: Sequence[MemorisedView], colours: np.ndarray | None,
                     n: int) -> np.ndarray | float:
        """What the `+colour` scorers subtract: the weight times each candidate's colour distance."""
        if not self.config.colour:
            return 0.0
        if colours is None or len(colours) != n:
            raise MatcherError(f"scorer {self.config.scorer!r} needs one colour signature per candidate")
        term: np.ndarray = self.config.colour * colour_distance(colours, self._view_signatures(views))
        return term

    def _view_signatures(self, views: Sequence[MemorisedView]) -> np.ndarray:
        """The views' colour signatures, each made once: a stored view's crop never changes."""
        key = tuple(v.view_id for v in views)
        if key not in self._signatures:
            self._signatures[key] = view_signatures([v.crop for v in views])
        return self._signatures[key]

    def _scores(self, name: str, positives: np.ndarray, candidates: np.ndarray) -> np.ndarray:
        cosine = (candidates @ positives.T).max(axis=1)
        if self.config.base == "cosine":
            return np.asarray(cosine, dtype=np.float64)
        others = self._other_embeddings(name, positives.shape[1])
        out = np.empty(len(candidates))
        for i in range(len(candidates)):
            negatives = np.concatenate([np.delete(candidates, i, axis=0), others])
            if len(negatives) == 0:
                # Nothing to contrast with: a shifted cosine keeps "found" meaning the same.
                out[i] = cosine[i] - self.config.cosine_threshold + self.config.threshold
                continue
            out[i] = _svm_score(positives, negatives, candidates[i], c=self.config.svm_c)
        return out

    def _views(self, name: str) -> list[MemorisedView]:
        """The memorised views of `name`, re-embedding those made by another model."""
        views = self.memory.views(name)
        stale = [v for v in views if v.embedding is None or v.model_id != self.embedder.model_id]
        if stale:
            fresh = self.embedder.embed([v.crop for v in stale])
            self.memory.set_embeddings([v.view_id for v in stale], fresh, model_id=self.embedder.model_id)
            views = self.memory.views(name)
        return views

    def _other_embeddings(self, name: str, dim: int) -> np.ndarray:
        """Views of the other named objects (at most MAX_OTHER_NEGATIVES), as extra negatives."""
        same = _SameName(name)
        rows = [_embeddings_of(self._views(n)) for n in self.memory.names() if n not in same]
        if not rows:
            return np.zeros((0, dim), np.float32)
        return np.concatenate(rows)[:MAX_OTHER_NEGATIVES]


class _SameName:
    """Membership test by normalised name."""

    def __init__(self, name: str) -> None:
        from toolkit.matcher.memory import normalise_name

        self._key, self._norm = normalise_name(name), normalise_name

    def __contains__(self, other: object) -> bool:
        return isinstance(other, str) and self._norm(other) == self._key


def _embeddings_of(views: Sequence[MemorisedView]) -> np.ndarray:
    return np.stack([np.asarray(v.embedding, dtype=np.float32) for v in views])


def _svm_score(positives: np.ndarray, negatives: np.ndarray, query: np.ndarray, *, c: float) -> float:
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.svm import LinearSVC

    x = np.concatenate([positives, negatives])
    y = np.concatenate([np.ones(len(positives)), np.zeros(len(negatives))])
    svm = LinearSVC(C=c, class_weight="balanced", max_iter=2000, random_state=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        svm.fit(x, y)
    return float(svm.decision_function(query[None])[0])


def _as_list(proposals: Sequence[Proposal] | np.ndarray) -> list[Proposal | np.ndarray]:
    if isinstance(proposals, np.ndarray):
        if proposals.ndim != 2 or proposals.shape[1] != 4:
            raise MatcherError(f"proposal boxes must be (N, 4) pixel xyxy, got shape {proposals.shape}")
        return list(proposals)
    return list(proposals)


def _crop(rgb: np.ndarray, depth_m: np.ndarray, proposal: Proposal | np.ndarray,
          intrinsics: Intrinsics) -> ObjectCrop:
    if isinstance(proposal, Proposal):
        return crop_object(rgb, depth_m, proposal.box_xyxy, intrinsics=intrinsics, mask=proposal.mask)
    return crop_object(rgb, depth_m, [float(v) for v in proposal], intrinsics=intrinsics)
