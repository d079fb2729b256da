"""Rankers over image features: per-image (linear RankNet), context-aware (set attention), absolute.

- :class:`LinearRanker`: the per-image ranker, ``s_j(x) = w_j . x + b_j`` for the M attributes,
  or with ``hidden > 0`` a one-hidden-layer RankNet, ``s(x) = W2 gelu(W1 x + b1) + b2``. Either
  way a prototype's strength with respect to a query is ``s_j(p) - s_j(q)``, a pure shift of the
  absolute scores, so rank matrices built from it give RRS = 2 x BRS exactly (docs/method.md).
- :class:`ContextRanker`: scores the set ``{q, p_1..p_N}`` together, in the spirit of Meng et al.
  ("Efficient Relative Attribute Learning using Graph Neural Networks", ECCV 2018): each item's
  features are embedded and passed through a few rounds of message passing over the fully connected
  graph of the set (multi-head attention + MLP, pre-norm residual), and a per-item readout is added
  to a per-image score (a :class:`LinearRanker`, initialised from the trained per-image ranker):
  ``s_j(x_i | set) = base_j(x_i) + g_j(h_i)``. The strength
  ``s_j(p_i | set) - s_j(q | set)`` then depends on q beyond a shift. The model is permutation
  equivariant over the set (no positional encoding), so the query is not special to it.
- :class:`AbsoluteHead`: a softmax classifier over the 8 OSR scene categories (the baseline of
  "absolute" attributes).

All heads take standardised features: ``(x - mean) / std`` with the training-set statistics, kept
in :class:`FeatureNorm` and stored in the model file.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["AbsoluteHead", "ContextRanker", "FeatureNorm", "LinearRanker", "SetBlock", "ranknet_loss"]


class FeatureNorm(nn.Module):
    """Standardise features with fixed (training-set) mean and std."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.mean = nn.Parameter(torch.zeros(dim), requires_grad=False)
        self.std = nn.Parameter(torch.ones(dim), requires_grad=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std


class LinearRanker(nn.Module):
    """Per-image RankNet head: ``(..., D)`` -> ``(..., M)`` attribute scores.

    ``hidden = 0``: one linear layer ``fc``. ``hidden > 0``: ``fc(gelu(hidden_fc(x)))``.
    """

    def __init__(self, dim: int, n_attributes: int, hidden: int = 0) -> None:
        super().__init__()
        self.hidden_units = int(hidden)
        self.hidden_fc = nn.Linear(dim, hidden) if hidden > 0 else None
        self.fc = nn.Linear(hidden if hidden > 0 else dim, n_attributes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.hidden_fc is not None:
            x = F.gelu(self.hidden_fc(x))
        out: torch.Tensor = self.fc(x)
        return out


class SetBlock(nn.Module):
    """One round of message passing over a fully connected set: attention, then an MLP."""

    def __init__(self, hidden: int, heads: int, dropout: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(hidden)
        self.attn = nn.MultiheadAttention(hidden, heads, dropout=dropout, batch_first=True)
        self.norm2 = nn.LayerNorm(hidden)
        self.mlp = nn.Sequential(
            nn.Linear(hidden, 2 * hidden), nn.GELU(), nn.Dropout(dropout), nn.Linear(2 * hidden, hidden)
        )

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        a = self.norm1(h)
        h = h + self.attn(a, a, a, need_weights=False)[0]
        out: torch.Tensor = h + self.mlp(self.norm2(h))
        return out


class ContextRanker(nn.Module):
    """Set-conditioned scores: ``(S, L, D)`` sets of L items -> ``(S, L, M)`` scores."""

    def __init__(
        self,
        dim: int,
        n_attributes: int,
        hidden: int = 128,
        layers: int = 2,
        heads: int = 4,
        dropout: float = 0.1,
        base_hidden: int = 0,
    ) -> None:
        super().__init__()
        self.hidden = hidden
        self.n_layers = layers
        self.heads = heads
        self.base_hidden = base_hidden
        # a plain nn.Linear when base_hidden = 0 keeps the tensor names of earlier model files
        self.base: nn.Module = (
            LinearRanker(dim, n_attributes, base_hidden) if base_hidden > 0 else nn.Linear(dim, n_attributes)
        )
        self.embed = nn.Sequential(nn.Dropout(dropout), nn.Linear(dim, hidden))
        self.blocks = nn.ModuleList([SetBlock(hidden, heads, dropout) for _ in range(layers)])
        self.norm = nn.LayerNorm(hidden)
        self.readout = nn.Linear(hidden, n_attributes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.embed(x)
        for block in self.blocks:
            h = block(h)
        out: torch.Tensor = self.base(x) + self.readout(self.norm(h))
        return out


class AbsoluteHead(nn.Module):
    """Scene-category classifier: ``(..., D)`` -> ``(..., K)`` logits."""

    def __init__(self, dim: int, n_classes: int) -> None:
        super().__init__()
        self.fc = nn.Linear(dim, n_classes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.fc(x)
        return out


def pair_differences(scores: torch.Tensor) -> torch.Tensor:
    """``scores[..., i, :] - scores[..., j, :]`` for every ordered pair.

    ``(..., L, M)`` -> ``(..., L, L, M)``.
    """
    return scores[..., :, None, :] - scores[..., None, :, :]


def stronger_pairs(strengths: torch.Tensor) -> torch.Tensor:
    """Where item ``i`` is stronger than item ``j`` on an attribute: ``(..., L, M)`` -> ``(..., L, L, M)``."""
    return strengths[..., :, None, :] > strengths[..., None, :, :]


def ranknet_loss(differences: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """The RankNet loss, the one pair loss of training: ``sum(softplus(-(s_i - s_j)) * w_ij)``.

    ``differences`` from :func:`pair_differences`; ``weight`` is what each ordered pair counts
    (0 where ``i`` is not stronger than ``j``; a mask from :func:`stronger_pairs`, possibly
    normalised).
    """
    return (F.softplus(-differences) * weight).sum()
