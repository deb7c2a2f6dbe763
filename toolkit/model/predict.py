"""Inference API: `IMDETR.predict` / `predict_batch` on raw RGB-D + text.

Defined behaviour on awkward input:
    * empty or whitespace-only text -> class ``instruction-not-supported``,
      probability 1, no phrases, no boxes (the model is not run);
    * text over the token limit -> truncated (``Prediction.truncated``);
      phrases can only come from the kept part;
    * depth NaN / inf / negative -> 0 = no reading;
    * wrong image/depth shape or dtype, non-string text, NaN proposals -> `ModelError`.
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field, replace

import numpy as np
import torch
from torch import nn

from toolkit.errors import ModelError
from toolkit.model import relations
from toolkit.model.config import IMDETRConfig
from toolkit.model.decode import decode_prediction, empty_text_prediction, query_coverage
from toolkit.model.features import (
    ImageFeatures,
    TextFeatures,
    collate,
    compute_image_features,
    compute_text_features,
    image_key,
    learned_query_inputs,
)
from toolkit.model.imdetr import Encoded, IMDETRModel, ModelInputs, batch_row
from toolkit.model.precision import resolve_precision
from toolkit.model.preprocess import check_depth, check_rgb, checked_proposals
from toolkit.model.records import Prediction, TypedPhrase
from toolkit.model.runtime import keep_freed_memory, torch_threads
from toolkit.model.spans import token_indices
from toolkit.model.text_encoder import CharSpan

log = logging.getLogger(__name__)

# (rgb (H, W, 3) uint8, depth_m (H, W) float32) -> (N, 4) pixel xyxy boxes. Bind
# camera intrinsics with functools.partial, e.g.
# partial(lambda rgb, d, k: propose(rgb, d, k), k=intrinsics).
ProposalFn = Callable[[np.ndarray, np.ndarray], "np.ndarray | Sequence[Sequence[float]]"]


TextFn = Callable[[Sequence[str]], list[TextFeatures]]


# A batch and its encoder output (`IMDETR.encoded`); the relation step reads one sample's.
Reading = tuple[ModelInputs, Encoded]


def _in_worker(fn: TextFn, texts: Sequence[str], threads: int) -> list[TextFeatures]:
    # Inference mode and OpenMP's thread count are per thread: the worker sets both itself.
    with torch_threads(threads), torch.inference_mode():
        return fn(texts)


@dataclass
class FeatureMemo:
    """Encoder outputs kept for reuse by one predictor (`IMDETR.reusing_features`).

    images: backbone features by `image_key` (the RGB-D bytes and the input size), at most
    `max_images`, the least recently used dropped first; texts: MiniLM features by string.
    `hits` / `misses` count image look-ups. Each entry is computed alone, as a batch-1 `predict`
    computes it, so a prediction made from reused features is the same, bit for bit.
    """

    max_images: int = 8
    images: OrderedDict[str, ImageFeatures] = field(default_factory=OrderedDict)
    texts: dict[str, TextFeatures] = field(default_factory=dict)
    hits: int = 0
    misses: int = 0

    def image(self, key: str) -> ImageFeatures | None:
        found = self.images.get(key)
        if found is None:
            self.misses += 1
            return None
        self.hits += 1
        self.images.move_to_end(key)
        return found

    def keep_image(self, key: str, feats: ImageFeatures) -> None:
        self.images[key] = feats
        while len(self.images) > self.max_images:
            self.images.popitem(last=False)


class IMDETR:
    """I-MDETR predictor.

    Args:
        model: a built (and usually trained) `IMDETRModel`; put in eval mode.
        proposal_fn: called as ``proposal_fn(rgb, depth_m)`` when ``predict`` is
            given no proposals (``proposals`` query mode only).
        precision: ``fp32`` (default, deterministic), ``bf16`` or ``auto``: the
            precision of the image backbone. MiniLM and the transformer always
            run in fp32 here: at inference batch sizes, bf16 autocast re-casts
            their weights on every call and costs more than its matmuls save
            (measured with `bench/bench_imdetr_latency.py`).
        phrase_grammar: decode phrases under the predicted class's grammar
            (default; `toolkit.model.phrase_decoding`); False for ablations.
        stage_threads: torch intra-op threads per stage during a predict call,
            with MiniLM on a worker thread beside the image backbone (default
            1: on this project's 2 shared cores, with the CLI's
            OMP_WAIT_POLICY=PASSIVE, one thread per stage side by side took
            about half the time of two threads per stage one after the other,
            `bench/bench_imdetr_latency.py`); None runs the stages one after
            the other with torch's own thread count.
        keep_heap: call `toolkit.model.runtime.keep_freed_memory` (default;
            process-wide): glibc then keeps freed activation buffers mapped
            instead of faulting them back in on every call. False leaves the
            C library's heap settings alone (for benchmarks).
        trace_backbone: run the fp32 backbone as a frozen TorchScript graph
            (default; `RGBBackbone.traced_for_inference`: same outputs, ~1 s
            to make here); False keeps the eager module.
        spatial_relations: resolve a phrase with a spatial relation ("the cup
            left of the bowl", "the food on the left") by the boxes' geometry
            (default; `toolkit.model.relations`): such a phrase costs the
            decoder once more per reading (the head, and a binary relation's
            landmark; the encoder's output is reused). False keeps the
            network's box.

    With a frozen backbone the predictor runs a BatchNorm-folded copy of it
    (`RGBBackbone.fused_for_inference`), made here: weights loaded into
    ``model.backbone`` later are not seen.
    """

    def __init__(
        self,
        model: IMDETRModel,
        *,
        proposal_fn: ProposalFn | None = None,
        precision: str = "fp32",
        phrase_grammar: bool = True,
        stage_threads: int | None = 1,
        keep_heap: bool = True,
        trace_backbone: bool = True,
        spatial_relations: bool = True,
    ) -> None:
        if stage_threads is not None and stage_threads < 1:
            raise ModelError(f"stage_threads must be >= 1 or None, got {stage_threads}")
        if keep_heap:
            keep_freed_memory()
        self.model = model.eval()
        self.phrase_grammar = phrase_grammar
        self.spatial_relations = spatial_relations
        self.stage_threads = stage_threads
        self._text_worker: ThreadPoolExecutor | None = None
        self._memo: FeatureMemo | None = None
        self.proposal_fn = proposal_fn
        self.precision = resolve_precision(precision)
        # A frozen backbone never changes, so a BatchNorm-folded, channels_last copy
        # can stand in for it (same features up to rounding, ~1.5x faster).
        self.backbone: nn.Module = model.backbone
        if model.config.freeze_backbone:
            fused = model.backbone.fused_for_inference()
            traceable = trace_backbone and self.precision == "fp32"
            self.backbone = fused.traced_for_inference(model.config.input_hw) if traceable else fused

    @property
    def config(self) -> IMDETRConfig:
        return self.model.config

    def predict(
        self,
        rgb: np.ndarray,
        depth_m: np.ndarray,
        text: str,
        proposals_xyxy: np.ndarray | None = None,
    ) -> Prediction:
        """Predict class, typed phrases and their boxes for one instruction.

        rgb: (H, W, 3) uint8, any size; depth_m: (H, W) metres, 0 = no reading;
        proposals_xyxy: (N, 4) pixel xyxy, or None to call ``proposal_fn``.
        Boxes in the result are pixel xyxy in this image.
        """
        props = None if proposals_xyxy is None else [proposals_xyxy]
        return self.predict_batch([rgb], [depth_m], [text], props)[0]

    def predict_batch(
        self,
        rgbs: Sequence[np.ndarray],
        depths_m: Sequence[np.ndarray],
        texts: Sequence[str],
        proposals_xyxy: Sequence[np.ndarray | None] | None = None,
    ) -> list[Prediction]:
        """`predict` over a batch (e.g. for replay); one `Prediction` per input, in order."""
        if not len(rgbs) == len(depths_m) == len(texts):
            raise ModelError(
                f"batch lengths differ: {len(rgbs)} images, {len(depths_m)} depths, {len(texts)} texts"
            )
        props_in: Sequence[np.ndarray | None] = (
            proposals_xyxy if proposals_xyxy is not None else [None] * len(rgbs)
        )
        if len(props_in) != len(rgbs):
            raise ModelError(f"{len(props_in)} proposal arrays for {len(rgbs)} images")
        results: list[Prediction | None] = [None] * len(rgbs)
        todo = []
        for i, text in enumerate(texts):
            if not isinstance(text, str):
                raise ModelError(f"text must be a str, got {type(text).__name__}")
            rgb = check_rgb(rgbs[i])
            depth = check_depth(depths_m[i], rgb.shape[:2])
            if not text.strip():
                results[i] = empty_text_prediction()
                continue
            todo.append((i, rgb, depth, text, self._proposals(rgb, depth, props_in[i])))
        if todo:
            for (i, *_), pred in zip(todo, self._run(todo), strict=True):
                results[i] = pred
        return [r for r in results if r is not None]

    def _proposals(
        self, rgb: np.ndarray, depth: np.ndarray, given: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The queries' normalised boxes and the input proposal each stands for (None: learned queries)."""
        height, width = rgb.shape[:2]
        if self.config.query_mode == "learned":
            return np.zeros((0, 4), dtype=np.float32), None
        if given is None:
            if self.proposal_fn is None:
                raise ModelError("no proposals given and the predictor has no proposal_fn")
            given = np.asarray(self.proposal_fn(rgb, depth), dtype=np.float32).reshape(-1, 4)
        return checked_proposals(given, width, height, self.config.num_queries)

    @torch.inference_mode()
    def _run(
        self, todo: list[tuple[int, np.ndarray, np.ndarray, str, tuple[np.ndarray, np.ndarray | None]]]
    ) -> list[Prediction]:
        rgbs = [t[1] for t in todo]
        texts = [t[3] for t in todo]
        images, text_feats = self.encode(rgbs, [t[2] for t in todo], texts)
        with torch_threads(self.stage_threads or 0):
            outputs, (inputs, encoded) = self.encoded_forward(images, text_feats, [t[4][0] for t in todo])
            predictions = [
                decode_prediction(
                    outputs,
                    k,
                    text=texts[k],
                    char_spans=text_feats[k].char_spans,
                    image_wh=(rgbs[k].shape[1], rgbs[k].shape[0]),
                    temperature=self.config.temperature,
                    truncated=text_feats[k].truncated,
                    phrase_grammar=self.phrase_grammar,
                    query_sources=todo[k][4][1],
                )
                for k in range(len(todo))
            ]
            if self.spatial_relations:
                predictions = [
                    self._resolve_relations(
                        pred, (batch_row(inputs, k), batch_row(encoded, k)), text_feats[k].char_spans,
                        todo[k][2], todo[k][4][1],
                    )
                    for k, pred in enumerate(predictions)
                ]
        return predictions

    def _resolve_relations(
        self,
        pred: Prediction,
        reading: Reading,
        char_spans: Sequence[CharSpan],
        depth_m: np.ndarray,
        query_sources: np.ndarray | None,
    ) -> Prediction:
        """`pred` with each relational phrase's box chosen by `toolkit.model.relations`."""
        phrases = list(pred.phrases)
        places: list[relations.Place] | None = None  # read from depth once, when a phrase needs them
        for n, phrase in enumerate(phrases):
            parse = relations.parse_relation(phrase.text) if phrase.box_xyxy is not None else None
            if parse is None:
                continue
            head_mass, landmark_mass = self.relation_coverage(reading, char_spans, phrase, parse)
            if places is None:
                places = relations.box_places(pred.boxes_xyxy, depth_m)
            landmark = None if landmark_mass is None else relations.best_query(landmark_mass)
            cands = relations.candidates(head_mass)
            pick = relations.pick_candidate(parse.relation, cands, places, head_mass, landmark)
            if pick is None:
                continue
            source = None if query_sources is None else int(query_sources[pick])
            score = min(1.0, float(head_mass[pick]))
            phrases[n] = replace(
                phrase,
                box_xyxy=places[pick].box_xyxy,
                box_score=score,
                proposal_index=source,
                relation=parse.relation,
            )
        return replace(pred, phrases=tuple(phrases))

    # The stages of `predict_batch`, public for benchmarks and for callers that
    # reuse one image's features across instructions. Inputs are already checked.

    @contextmanager
    def reusing_features(self, memo: FeatureMemo) -> Iterator[FeatureMemo]:
        """Inside, predictions take image and text features from `memo` where it has them, and keep
        there those they compute (one image and one text at a time, as a batch-1 `predict` does): for
        callers that read one image with several texts, or one text in several images (a replay)."""
        before, self._memo = self._memo, memo
        try:
            yield memo
        finally:
            self._memo = before

    def encode(
        self, rgbs: Sequence[np.ndarray], depths_m: Sequence[np.ndarray], texts: Sequence[str]
    ) -> tuple[list[ImageFeatures], list[TextFeatures]]:
        """`image_features` and `text_features`, side by side when ``stage_threads`` is set."""
        if self._memo is not None:
            return self._encode_reusing(rgbs, depths_m, texts, self._memo)
        return self._encode_all(rgbs, depths_m, texts)

    def _encode_all(
        self, rgbs: Sequence[np.ndarray], depths_m: Sequence[np.ndarray], texts: Sequence[str]
    ) -> tuple[list[ImageFeatures], list[TextFeatures]]:
        if self.stage_threads is None:
            return self.image_features(rgbs, depths_m), self.text_features(texts)
        if self._text_worker is None:
            self._text_worker = ThreadPoolExecutor(1, thread_name_prefix="imdetr-text")
        with torch_threads(self.stage_threads):
            text_job = self._text_worker.submit(_in_worker, self.text_features, texts, self.stage_threads)
            images = self.image_features(rgbs, depths_m)
            return images, text_job.result()

    def _encode_reusing(
        self,
        rgbs: Sequence[np.ndarray],
        depths_m: Sequence[np.ndarray],
        texts: Sequence[str],
        memo: FeatureMemo,
    ) -> tuple[list[ImageFeatures], list[TextFeatures]]:
        """`encode` one sample at a time through `memo`; what it lacks is computed alone."""
        images, text_feats = [], []
        for rgb, depth, text in zip(rgbs, depths_m, texts, strict=True):
            key = image_key(rgb, depth, self.config.input_hw)
            image, known = memo.image(key), memo.texts.get(text)
            if image is None and known is None:
                (image,), (known,) = self._encode_all([rgb], [depth], [text])
            elif image is None:
                with torch_threads(self.stage_threads or 0):
                    (image,) = self.image_features([rgb], [depth])
            elif known is None:
                with torch_threads(self.stage_threads or 0):
                    (known,) = self.text_features([text])
            assert image is not None and known is not None
            memo.keep_image(key, image)
            memo.texts[text] = known
            images.append(image)
            text_feats.append(known)
        return images, text_feats

    def relation_coverage(
        self,
        reading: Reading,
        char_spans: Sequence[CharSpan],
        phrase: TypedPhrase,
        parse: relations.RelationParse,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Each query's coverage of the phrase's head, and of its landmark (None for a
        superlative): the decoder run again over one sample's encoder output (`reading`, a batch
        of one) with the rest of the phrase's tokens hidden from it. The encoder is not run
        again: its output already holds every token, and only what the queries read changes."""
        inputs, encoded = reading
        masses = []
        for part in ("head",) if parse.landmark is None else ("head", "landmark"):
            start, end = (phrase.start + offset for offset in parse.left_out(part))
            hidden = token_indices(char_spans, start, end)
            text_pad = inputs.text_pad.clone()
            text_pad[0, hidden] = True
            outputs = self.model.decode(inputs, encoded, text_pad)
            coverage = query_coverage(outputs, 0, len(char_spans), self.config.temperature)
            kept = [i for i in token_indices(char_spans, phrase.start, phrase.end) if i not in hidden]
            masses.append(coverage[:, kept].sum(-1).numpy())
        return masses[0], (masses[1] if len(masses) > 1 else None)

    def image_features(
        self, rgbs: Sequence[np.ndarray], depths_m: Sequence[np.ndarray]
    ) -> list[ImageFeatures]:
        """Backbone features of checked (H, W, 3) uint8 images and (H, W) float32 depths."""
        return compute_image_features(
            self.model, rgbs, depths_m, precision=self.precision, backbone=self.backbone
        )

    def text_features(self, texts: Sequence[str]) -> list[TextFeatures]:
        """MiniLM features of non-empty texts (fp32)."""
        return compute_text_features(self.model, texts, precision="fp32")

    def forward(
        self,
        images: Sequence[ImageFeatures],
        texts: Sequence[TextFeatures],
        proposals: Sequence[np.ndarray],
    ) -> dict[str, torch.Tensor]:
        """Transformer and heads (fp32); proposals per image (N_i, 4) normalised cxcywh (see `collate`)."""
        return self.encoded_forward(images, texts, proposals)[0]

    def encoded_forward(
        self,
        images: Sequence[ImageFeatures],
        texts: Sequence[TextFeatures],
        proposals: Sequence[np.ndarray],
    ) -> tuple[dict[str, torch.Tensor], Reading]:
        """`forward`'s outputs, and its batch and encoder output, for `relation_coverage`."""
        inputs, encoded = self.encoded(images, texts, proposals)
        return self.model.decode(inputs, encoded), (inputs, encoded)

    def encoded(
        self,
        images: Sequence[ImageFeatures],
        texts: Sequence[TextFeatures],
        proposals: Sequence[np.ndarray],
    ) -> Reading:
        """The batch and the cross-modal encoder's output, without the decoder (what the heads
        fitted on the frozen network read: `Encoded.text_memory`)."""
        inputs = collate(images, texts, proposals, self.config.num_queries)
        if self.config.query_mode == "learned":
            inputs = learned_query_inputs(inputs, self.config.num_queries)
        return inputs, self.model.encode(inputs)
