"""Few-shot matching of named objects: RGB-D proposals, crop embeddings, a persistent memory.

- (the RGB-D proposals and object crops it uses are `toolkit.perception`'s)
- memory.py: `ObjectMemory`, named objects and their views in SQLite.
- network.py / embedders.py: the ArcFace-trained embedding net; the EfficientNet-Lite0 baseline.
- matching.py: `FewShotMatcher.memorise` / `.find` (by default cosine similarity to the memorised
  views less a colour distance; the paper's SVM over memorised views vs the scene is `scorer="svm"`).
- colour.py: an object's colour relative to the table behind it (the lamp divided out).
- checkpoint.py: `load_matcher()` (the shipped checkpoint by default).
- dataset.py / occlusion.py / train.py / commands.py: training data (appearance variants from
  toolkit/sim/appearance.py), training, the CLI command.
- evaluation.py: identification episodes for benchmarks.

Importing this package loads neither torch nor mujoco.
"""

from toolkit.matcher.checkpoint import load_matcher
from toolkit.matcher.matching import FewShotMatcher, MatchConfig, MatchResult
from toolkit.matcher.memory import MemorisedView, ObjectMemory, normalise_name

__all__ = [
    "FewShotMatcher",
    "MatchConfig",
    "MatchResult",
    "MemorisedView",
    "ObjectMemory",
    "load_matcher",
    "normalise_name",
]
