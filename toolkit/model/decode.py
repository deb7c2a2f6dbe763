"""Raw outputs of one image -> `Prediction` (pixel xyxy boxes, typed phrases).

A phrase's box is that of the query that best covers its tokens: the mean of
(a) the query's soft-token probability mass on the phrase's tokens and
(b) its contrastive-alignment mass there (softmax over the text's tokens,
temperature as in training). That mean is the phrase's ``box_score``.
In a pick-and-place reading, a checkpoint with the role head also gives each
phrase its role (`toolkit.model.roles.phrase_role`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from toolkit.model.boxes import denormalise_cxcywh
from toolkit.model.phrase_decoding import decode_phrases
from toolkit.model.records import INSTRUCTION_CLASSES, Prediction, TypedPhrase
from toolkit.model.roles import phrase_role
from toolkit.model.text_encoder import CharSpan


def query_coverage(
    outputs: dict[str, torch.Tensor], i: int, n_tokens: int, temperature: float
) -> torch.Tensor:
    """(Q_valid, n_tokens) coverage of each token per query: mean of soft-token and alignment probs.
    Tokens the outputs' ``text_pad`` hides (`IMDETRModel.decode`) get none."""
    valid = ~outputs["query_pad"][i]
    soft = outputs["pred_logits"][i, valid].float().softmax(-1)[:, :n_tokens]
    sim = outputs["proj_queries"][i, valid] @ outputs["proj_tokens"][i, :n_tokens].T / temperature
    hidden = outputs["text_pad"][i, :n_tokens]
    return (soft + sim.float().masked_fill(hidden[None], float("-inf")).softmax(-1)) / 2


def ground_tokens(coverage: torch.Tensor, token_idx: Sequence[int]) -> tuple[int, float]:
    """Best query for a set of tokens and its score; (-1, 0.0) without queries or tokens."""
    if coverage.shape[0] == 0 or not token_idx:
        return -1, 0.0
    mass = coverage[:, list(token_idx)].sum(-1)
    best = int(mass.argmax())
    return best, float(mass[best].clamp(max=1.0))


def decode_prediction(
    outputs: dict[str, torch.Tensor],
    i: int,
    *,
    text: str,
    char_spans: tuple[CharSpan, ...],
    image_wh: tuple[int, int],
    temperature: float,
    truncated: bool,
    phrase_grammar: bool = True,
    query_sources: np.ndarray | None = None,
) -> Prediction:
    """Prediction for image ``i`` of a batch of `IMDETRModel.forward` outputs.

    ``phrase_grammar``: decode phrases under the predicted class's grammar
    (`toolkit.model.phrase_decoding`); False keeps only the word and BIO
    constraints (for ablations). ``query_sources[k]``: the index, among the
    proposals the caller gave, of the proposal query k started from; each
    phrase then keeps it as ``proposal_index`` (None for learned queries).
    """
    n_tokens = len(char_spans)
    probs = outputs["class_logits"][i].float().softmax(-1)
    instruction_class = INSTRUCTION_CLASSES[int(probs.argmax())]
    valid = ~outputs["query_pad"][i]
    boxes_px = denormalise_cxcywh(outputs["pred_boxes"][i, valid], *image_wh)
    box_scores = 1.0 - outputs["pred_logits"][i, valid].float().softmax(-1)[:, -1]
    coverage = query_coverage(outputs, i, n_tokens, temperature)
    tag_probs = outputs["bio_logits"][i, :n_tokens].float().softmax(-1).numpy()
    role_logits = outputs.get("role_logits") if instruction_class == "pick-and-place" else None
    phrases = []
    grammar_class = instruction_class if phrase_grammar else None
    for span in decode_phrases(tag_probs, char_spans, text, grammar_class):
        query, score = ground_tokens(coverage, span.token_indices)
        box = None if query < 0 else tuple(float(v) for v in boxes_px[query])
        source = None if query < 0 or query_sources is None else int(query_sources[query])
        role, role_score = (None, 0.0)
        if role_logits is not None:
            role, role_score = phrase_role(role_logits[i, :n_tokens], span.token_indices)
        phrases.append(
            TypedPhrase(
                text=text[span.start : span.end],
                start=span.start,
                end=span.end,
                entity_type=span.entity_type,
                score=span.score,
                box_xyxy=box,  # type: ignore[arg-type]
                box_score=score,
                proposal_index=source,
                role=role,
                role_score=role_score,
            )
        )
    return Prediction(
        instruction_class=instruction_class,
        class_probs={c: float(p) for c, p in zip(INSTRUCTION_CLASSES, probs.tolist(), strict=True)},
        phrases=tuple(phrases),
        boxes_xyxy=boxes_px.reshape(-1, 4),
        box_scores=box_scores.numpy().astype(np.float32),
        truncated=truncated,
    )


def empty_text_prediction() -> Prediction:
    """The defined result for an empty (or whitespace-only) instruction."""
    probs = {c: float(c == "instruction-not-supported") for c in INSTRUCTION_CLASSES}
    return Prediction(
        instruction_class="instruction-not-supported",
        class_probs=probs,
        phrases=(),
        boxes_xyxy=np.zeros((0, 4), dtype=np.float32),
        box_scores=np.zeros((0,), dtype=np.float32),
    )
