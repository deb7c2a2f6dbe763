"""Proposal masks as the label image the skills grasp from.

A trial's skills never see the simulator's instance mask: they get this
image, where proposal k (in the order given) is label k + 1 and everything
else 0, so `skills.pick` takes the segment of the proposal inside its box.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from toolkit.errors import PerceptionError
from toolkit.perception.proposals import Proposal

# Label 255 is the robot's in the skills' convention; proposals stay below it.
MAX_PROPOSAL_LABELS = 254


def proposal_labels(proposals: Sequence[Proposal], shape: tuple[int, int]) -> np.ndarray:
    """(H, W) uint8 label image: proposal k is k + 1, background 0.

    Where masks overlap (their one-pixel margins can), the later proposal
    wins; `propose` orders proposals largest first, so a small object keeps
    its outline against a large neighbour.
    """
    if len(proposals) > MAX_PROPOSAL_LABELS:
        raise PerceptionError(f"{len(proposals)} proposals: at most {MAX_PROPOSAL_LABELS} fit a label image")
    labels = np.zeros(shape, dtype=np.uint8)
    for k, proposal in enumerate(proposals):
        if proposal.mask.shape != shape:
            raise PerceptionError(f"proposal {k} has a {proposal.mask.shape} mask for a {shape} image")
        labels[proposal.mask] = k + 1
    return labels
