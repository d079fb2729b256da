"""Step 3 of training: fit the heads on standardised features, and fine-tune the backbone.

- the per-image RankNet ranker, full batch over all training pairs of different attribute
  strength, Adam, L2 penalty;
- the context-aware set ranker, initialised from the per-image ranker and trained on random
  training sets of ``set_size`` images with the RankNet loss over every ordered pair in a set;
- the absolute head: softmax regression over the 8 scene categories;
- optionally, the top of EfficientNet-Lite0 fine-tuned with the RankNet loss.

Every ranking loss is :func:`~relattr_viz.attributes.rankers.ranknet_loss`.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from numpy.typing import NDArray

from relattr_viz.attributes.rankers import (
    AbsoluteHead,
    ContextRanker,
    LinearRanker,
    pair_differences,
    ranknet_loss,
    stronger_pairs,
)
from relattr_viz.attributes.settings import TrainSettings
from relattr_viz.batching import batch_slices
from relattr_viz.features.efficientnet import (
    EfficientNetLite0,
    EfficientNetLite0Extractor,
    load_imagenet_state_dict,
)
from relattr_viz.features.preprocess import preprocess_batch
from relattr_viz.progress import StageProgress

__all__ = ["finetune_backbone", "fit_absolute", "fit_context", "fit_linear", "sample_sets", "set_loss"]


def _strengths(table: NDArray[np.int64], cats: NDArray[np.int64]) -> torch.Tensor:
    """``(n, M)`` category-level strengths of each image."""
    return torch.from_numpy(table.T[cats].astype(np.float32))


def fit_linear(
    z: torch.Tensor, cats: NDArray[np.int64], table: NDArray[np.int64], s: TrainSettings
) -> LinearRanker:
    """Full-batch RankNet over every training pair of different strength (dense n x n x M masks).

    A linear head starts from zero; a hidden layer from PyTorch's default (seeded) init. The L2
    penalty applies to every weight matrix.
    """
    model = LinearRanker(z.shape[1], table.shape[0], s.linear_hidden)
    if model.hidden_fc is None:
        torch.nn.init.zeros_(model.fc.weight)
        torch.nn.init.zeros_(model.fc.bias)
    weights = [model.fc.weight] + ([model.hidden_fc.weight] if model.hidden_fc is not None else [])
    mask = stronger_pairs(_strengths(table, cats)).float()  # (n, n, M): row image stronger than column
    weight = mask / mask.sum(dim=(0, 1)).clamp(min=1)  # each attribute's pairs weigh 1 in total
    opt = torch.optim.Adam(model.parameters(), lr=s.linear_lr)
    for _ in range(s.linear_steps):
        opt.zero_grad()
        loss = ranknet_loss(pair_differences(model(z)), weight) + s.linear_l2 * sum(
            (w**2).sum() for w in weights
        )
        loss.backward()  # type: ignore[no-untyped-call]
        opt.step()
    return model


def fit_absolute(z: torch.Tensor, cats: NDArray[np.int64], k: int, s: TrainSettings) -> AbsoluteHead:
    model = AbsoluteHead(z.shape[1], k)
    target = torch.from_numpy(cats)
    opt = torch.optim.Adam(model.parameters(), lr=0.01)
    for _ in range(s.absolute_steps):
        opt.zero_grad()
        loss = F.cross_entropy(model(z), target) + s.absolute_l2 * (model.fc.weight**2).sum()
        loss.backward()  # type: ignore[no-untyped-call]
        opt.step()
    return model


def sample_sets(rng: np.random.Generator, n_items: int, n_sets: int, size: int) -> NDArray[np.int64]:
    """``(n_sets, size)`` indices, distinct within each set."""
    keys = rng.random((n_sets, n_items))
    return np.argsort(keys, axis=1)[:, :size].astype(np.int64)


def set_loss(scores: torch.Tensor, strengths: torch.Tensor) -> torch.Tensor:
    """The RankNet loss averaged over the ordered pairs of different strength within each set."""
    mask = stronger_pairs(strengths)
    return ranknet_loss(pair_differences(scores), mask) / mask.sum().clamp(min=1)


def _context_model(dim: int, m: int, init: LinearRanker, s: TrainSettings) -> ContextRanker:
    model = ContextRanker(
        dim,
        m,
        hidden=s.context_hidden,
        layers=s.context_layers,
        heads=s.context_heads,
        dropout=s.context_dropout,
        base_hidden=init.hidden_units,
    )
    model.base.load_state_dict(init.state_dict() if init.hidden_units else init.fc.state_dict())
    if s.context_freeze_base:
        # the set part is a correction on top of the trained per-image ranker, which stays as it is
        for p in model.base.parameters():
            p.requires_grad_(False)
    torch.nn.init.zeros_(model.readout.weight)
    torch.nn.init.zeros_(model.readout.bias)
    return model


def fit_context(
    z: torch.Tensor,
    cats: NDArray[np.int64],
    table: NDArray[np.int64],
    init: LinearRanker,
    s: TrainSettings,
    rng: np.random.Generator,
    progress: StageProgress | None,
) -> ContextRanker:
    model = _context_model(z.shape[1], table.shape[0], init, s)
    strengths = _strengths(table, cats)
    trainable = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(trainable, lr=s.context_lr, weight_decay=s.context_weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, s.context_steps))
    model.train()
    for step in range(s.context_steps):
        idx = torch.from_numpy(sample_sets(rng, len(z), s.context_batch, s.set_size))
        opt.zero_grad()
        loss = set_loss(model(z[idx]), strengths[idx])
        loss.backward()  # type: ignore[no-untyped-call]
        opt.step()
        sched.step()
        if progress is not None and (step + 1) % 100 == 0:
            progress("train-context", step + 1, s.context_steps)
    model.eval()
    return model


def _trunk_activations(net: EfficientNetLite0, arrays: list[NDArray[np.uint8]], upto: int) -> torch.Tensor:
    """The frozen part's output for each image and then each mirror image: ``(2n, C, h, w)``."""
    to_t = EfficientNetLite0Extractor(device="cpu").to_tensor
    squares = preprocess_batch(arrays, EfficientNetLite0Extractor.input_size)
    cached: list[torch.Tensor] = []
    with torch.inference_mode():
        for flip in (False, True):
            for part in batch_slices(len(squares), 32):
                sq = squares[part]
                if flip:
                    sq = np.ascontiguousarray(sq[:, :, ::-1])
                cached.append(net.trunk(to_t(sq), upto).clone())
    return torch.cat(cached).clone()


def finetune_backbone(
    arrays: list[NDArray[np.uint8]],
    cats: NDArray[np.int64],
    table: NDArray[np.int64],
    s: TrainSettings,
    rng: np.random.Generator,
    progress: StageProgress | None,
) -> dict[str, torch.Tensor]:
    """Fine-tune EfficientNet-Lite0 blocks ``finetune_from_block``.. and the head with RankNet.

    The stem and earlier blocks stay frozen (their activations for each training image and its
    mirror image are computed once); batch-norm statistics stay frozen (eval mode) and only the
    weights of the top blocks, the head conv and its batch-norm affine move. A linear RankNet head
    is trained jointly on the pooled feature (it is discarded: the stored heads are refitted on
    the fine-tuned features). Returns the backbone state dict (float16, without the classifier).
    """
    net = EfficientNetLite0()
    net.load_state_dict(load_imagenet_state_dict(), strict=True)
    net.eval()
    k = s.finetune_from_block
    acts = _trunk_activations(net, arrays, k)  # originals, then mirrors
    n = len(arrays)
    for p in net.parameters():
        p.requires_grad_(False)
    trainable = net.top_parameters(k)
    for p in trainable:
        p.requires_grad_(True)
    head = LinearRanker(EfficientNetLite0.feature_dim, table.shape[0])
    opt = torch.optim.AdamW(
        [{"params": trainable, "lr": s.finetune_lr}, {"params": head.parameters(), "lr": 1e-2}],
        weight_decay=1e-4,
    )
    strengths = _strengths(table, cats)
    steps = max(1, s.finetune_epochs * n // s.finetune_batch)
    for step in range(steps):
        idx = rng.choice(n, size=min(s.finetune_batch, n), replace=False)
        flips = rng.integers(0, 2, size=len(idx))
        opt.zero_grad()
        f = net.top(acts[torch.from_numpy(idx + n * flips)], k)
        z = (f - f.mean(0).detach()) / (f.std(0).detach() + 1e-3)
        loss = set_loss(head(z), strengths[torch.from_numpy(idx)])
        loss.backward()  # type: ignore[no-untyped-call]
        opt.step()
        if progress is not None and (step + 1) % 10 == 0:
            progress("finetune", step + 1, steps)
    return {
        name: v.detach().to(torch.float16).clone()
        for name, v in net.state_dict().items()
        if not name.startswith("_fc.") and not name.endswith("num_batches_tracked")
    }
