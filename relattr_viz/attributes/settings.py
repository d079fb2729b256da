"""Training hyper-parameters, in a module of their own so that the CLI reads the defaults
without importing torch (``relattr-viz --help`` stays fast)."""

from __future__ import annotations

from dataclasses import dataclass

from relattr_viz.errors import ConfigError

__all__ = [
    "DEFAULT_FEATURES",
    "DEFAULT_RANKER",
    "DEFAULT_TRAIN_PER_CATEGORY",
    "MAX_AUGMENT_COPIES",
    "TrainSettings",
]

#: the feature extractor and ranker of the shipped default model
DEFAULT_FEATURES = "efficientnet-lite0-bands"
DEFAULT_RANKER = "linear"
#: training images per OSR category (the rest are held out)
DEFAULT_TRAIN_PER_CATEGORY = 100
#: the most photometric copies of a training image
MAX_AUGMENT_COPIES = 16


@dataclass(frozen=True)
class TrainSettings:
    """Hyper-parameters (recorded in the model card)."""

    linear_hidden: int = 256
    linear_steps: int = 300
    linear_lr: float = 1e-3
    linear_l2: float = 1e-3
    absolute_steps: int = 300
    absolute_l2: float = 1e-3
    context_steps: int = 1500
    context_batch: int = 64
    context_lr: float = 1e-3
    context_weight_decay: float = 0.05
    context_hidden: int = 128
    context_layers: int = 2
    context_heads: int = 4
    context_dropout: float = 0.1
    context_freeze_base: bool = True
    set_size: int = 9
    eval_sets: int = 2000
    finetune_epochs: int = 0
    finetune_from_block: int = 8
    finetune_lr: float = 1e-4
    finetune_batch: int = 64
    #: photometric copies of each training image added to the training pool (see :mod:`.augment`)
    augment_copies: int = 3

    def __post_init__(self) -> None:
        if not 0 <= self.augment_copies <= MAX_AUGMENT_COPIES:
            raise ConfigError(
                f"must be in 0..{MAX_AUGMENT_COPIES}, got {self.augment_copies}", option="augment_copies"
            )
