"""Perception: what turns a camera's observation into objects, with no simulator truth.

- observation.py: `Observation`, one RGB-D image with its calibration and time.
- proposals.py: `propose(rgb, depth_m, intrinsics)` -> class-agnostic object proposals (boxes + masks).
- labels.py: `proposal_labels`, proposal masks as the label image the skills grasp from.
- crops.py: the RGB-D crop of one object and the network input made from it.

`toolkit.model` and `toolkit.matcher` import this package; it imports neither.
"""

from toolkit.perception.crops import ObjectCrop, crop_object
from toolkit.perception.labels import proposal_labels
from toolkit.perception.observation import Observation
from toolkit.perception.proposals import Proposal, ProposalConfig, propose, propose_boxes

__all__ = [
    "ObjectCrop",
    "Observation",
    "Proposal",
    "ProposalConfig",
    "crop_object",
    "proposal_labels",
    "propose",
    "propose_boxes",
]
