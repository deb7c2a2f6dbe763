"""The report's pictures as PNG bytes: bar charts with their intervals, the class confusion matrix,
and failed trials drawn with their boxes.

Charts use matplotlib's object API on an Agg canvas (no pyplot, so no
global figure state and no display needed). Trial pictures are drawn with
OpenCV in the colours of the paper's figures: ground truth green, the
predicted src pink, the predicted dst orange.
"""

from __future__ import annotations

import io
from collections.abc import Sequence

import numpy as np

from toolkit.evaluate.statistics import Rate

GT_COLOUR = (40, 180, 60)
SRC_COLOUR = (230, 80, 170)
DST_COLOUR = (250, 150, 30)
_PALETTE = ("#3b6ea8", "#d9822b", "#4c9a5b", "#8e5ea2", "#c44e52", "#64b5cd")
_GREYS = ("#b5b5b5", "#7f7f7f", "#d5d5d5", "#5f5f5f")


def _png(fig: object) -> bytes:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    buffer = io.BytesIO()
    FigureCanvasAgg(fig).print_png(buffer)  # type: ignore[arg-type]
    return buffer.getvalue()


def _new_figure(width: float, height: float) -> object:
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=110, layout="constrained")


def rate_bars(
    groups: Sequence[str],
    series: dict[str, Sequence[Rate | None]],
    *,
    title: str,
    reference: tuple[str, ...] = (),
) -> bytes:
    """Grouped bars of rates (percent), one bar per series in each group, with 95% Wilson intervals;
    the `reference` series (published values) are drawn in grey without intervals."""
    fig = _new_figure(7.0, 3.4)
    ax = fig.add_subplot()  # type: ignore[attr-defined]
    width = 0.8 / max(1, len(series))
    x = np.arange(len(groups))
    palette, greys = iter(_PALETTE), iter(_GREYS)
    for i, (name, rates) in enumerate(series.items()):
        values = [100 * r.value if r is not None and r.n else np.nan for r in rates]
        errors = np.array([_error_bar(r) for r in rates]).T
        is_reference = name in reference
        ax.bar(
            x + (i - (len(series) - 1) / 2) * width, values, width, label=name,
            color=next(greys) if is_reference else next(palette),
            yerr=None if is_reference else errors, capsize=3,
        )
    ax.set_xticks(x, groups)
    ax.set_ylim(0, 105)
    ax.set_ylabel("%")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, loc="upper center", ncol=4, bbox_to_anchor=(0.5, -0.1), frameon=False)
    ax.grid(axis="y", alpha=0.3)
    return _png(fig)


def _error_bar(rate: Rate | None) -> tuple[float, float]:
    if rate is None or not rate.n:
        return (np.nan, np.nan)
    low, high = rate.wilson95()
    return (100 * (rate.value - low), 100 * (high - rate.value))


def confusion_image(labels: Sequence[str], counts: np.ndarray, *, title: str) -> bytes:
    """A confusion matrix (rows: annotated class, columns: predicted) with its counts written in."""
    fig = _new_figure(4.8, 3.8)
    ax = fig.add_subplot()  # type: ignore[attr-defined]
    ax.imshow(counts, cmap="Blues")
    top = counts.max() if counts.size else 0
    for (i, j), value in np.ndenumerate(counts):
        ax.text(j, i, str(int(value)), ha="center", va="center",
                color="white" if top and value > top / 2 else "black", fontsize=9)
    short = [label.replace("instruction-not-supported", "not-supported") for label in labels]
    ax.set_xticks(range(len(labels)), short, rotation=20, fontsize=8)
    ax.set_yticks(range(len(labels)), short, fontsize=8)
    ax.set_xlabel("predicted")
    ax.set_ylabel("annotated")
    ax.set_title(title, fontsize=10)
    return _png(fig)


def count_bars(counts: dict[str, dict[str, int]], *, title: str) -> bytes:
    """Horizontal bars of failure counts by reason, one colour per condition."""
    reasons = sorted({r for c in counts.values() for r in c})
    fig = _new_figure(6.5, 0.45 * max(3, len(reasons)) + 1.0)
    ax = fig.add_subplot()  # type: ignore[attr-defined]
    height = 0.8 / max(1, len(counts))
    y = np.arange(len(reasons))
    for i, (condition, by_reason) in enumerate(counts.items()):
        values = [by_reason.get(r, 0) for r in reasons]
        ax.barh(y + (i - (len(counts) - 1) / 2) * height, values, height, label=condition,
                color=_PALETTE[i % len(_PALETTE)])
    ax.set_yticks(y, reasons, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("failed trials")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    return _png(fig)


def trial_picture(
    rgb: np.ndarray, boxes: dict[str, Sequence[float] | None], truth: dict[str, Sequence[float] | None]
) -> bytes:
    """The trial's view with the ground-truth boxes (green) and the predicted src / dst (pink / orange);
    other predicted roles (object_to_be_named) are drawn pink."""
    import cv2

    image = np.ascontiguousarray(rgb[..., ::-1])  # OpenCV draws in BGR
    for role, box in truth.items():
        _draw(image, box, GT_COLOUR, f"gt {role}")
    for role, box in boxes.items():
        _draw(image, box, DST_COLOUR if role == "dst" else SRC_COLOUR, role)
    ok, encoded = cv2.imencode(".png", image)
    if not ok:
        raise ValueError("could not encode a trial picture as PNG")
    return encoded.tobytes()


def _draw(image: np.ndarray, box: Sequence[float] | None, rgb: tuple[int, int, int], label: str) -> None:
    import cv2

    if box is None:
        return
    x0, y0, x1, y1 = (round(v) for v in box)
    bgr = rgb[::-1]
    cv2.rectangle(image, (x0, y0), (x1, y1), bgr, 2)
    cv2.putText(image, label, (x0 + 2, max(10, y0 - 4)), cv2.FONT_HERSHEY_SIMPLEX, 0.4, bgr, 1, cv2.LINE_AA)
