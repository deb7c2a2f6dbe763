"""I-MDETR: MDETR extended with entity types and an instruction class.

Importing this package is light; torch and transformers load in the modules
that use them (`imdetr`, `predict`, `train`, `checkpoint`).

Public entry points:
    records:    `GroundingSample`, `TargetPhrase`, `Prediction`, `TypedPhrase`
    config:     `IMDETRConfig`, `TrainConfig`
    predict:    `Predictor` (`predict`, `predict_batch`)
    train:      `train_imdetr`
    checkpoint: `save_checkpoint`, `load_checkpoint`
"""

from toolkit.model.config import IMDETRConfig, TrainConfig
from toolkit.model.records import (
    ENTITY_TYPES,
    INSTRUCTION_CLASSES,
    GroundingSample,
    Prediction,
    TargetPhrase,
    TypedPhrase,
)

__all__ = [
    "ENTITY_TYPES",
    "INSTRUCTION_CLASSES",
    "GroundingSample",
    "IMDETRConfig",
    "Prediction",
    "TargetPhrase",
    "TrainConfig",
    "TypedPhrase",
]
