"""Train relative-attribute models on OSR and write the model file plus its model card.

``train_attributes(osr_dir, features, ranker, out)`` reads OSR (see :mod:`.osr`), extracts
features once (kept in memory for the run), and trains on the training split:

- the per-image linear RankNet ranker (always: it gives the per-image scores), full batch over all
  training pairs of different attribute strength, Adam, L2 penalty;
- the context-aware set ranker (``ranker`` = ``context`` or ``both``; the two are the same file,
  since the per-image ranker is always kept), initialised from the linear ranker and trained on
  random training sets of ``set_size`` images with the RankNet loss over every ordered pair in a set;
- the absolute head: softmax regression over the 8 scene categories.

Split: when the folder has ``train/`` and ``test/`` (the 15-Scene copy) the course split is used:
``train/`` (100 images per category) for training, ``test/`` (the other 1,888) held out. Otherwise
a seeded random split per category: ``train_per_category`` images for training, the rest held out.
``train_per_category`` / ``test_per_category`` also cap the course split (seeded subsample; used by
the tests).

Evaluation, always on held-out images and on the weights as stored (float16 heads):

- per-image ranker: every held-out pair of images of different category-level strength (ties
  excluded), per attribute; a pair counts as correct when the stronger image scores higher
  (equal scores count 1/2);
- context ranker: ``eval_sets`` random held-out sets of ``set_size`` images (seeded); every ordered
  pair in a set of different strength is counted, scored with the set-conditioned scores. The
  per-image ranker is reported on the same sets too (``linear_on_sets``), for a like-for-like
  comparison;
- absolute head: top-1 scene-category accuracy.

The model card is written beside the weights as ``<out stem>.card.json`` (``x.safetensors`` ->
``x.card.json``). Its top-level ``mean_accuracy`` is that of the best ranker kind in the file, named
by ``mean_accuracy_ranker``; each kind's own figure is under ``accuracy``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from numpy.typing import NDArray

from relattr_viz.atomic import atomic_write, check_distinct, check_output_path
from relattr_viz.attributes.augment import augmented_copies
from relattr_viz.attributes.model import AttributeModel, load_model, save_model
from relattr_viz.attributes.osr import (
    OSR_CATEGORIES,
    Orderings,
    OsrDataset,
    attribute_pairs,
    load_images,
    load_orderings_csv,
    read_osr,
)
from relattr_viz.attributes.rankers import AbsoluteHead, ContextRanker, LinearRanker
from relattr_viz.attributes.settings import TrainSettings
from relattr_viz.errors import ConfigError, DatasetError
from relattr_viz.features import FeatureExtractor, get_extractor
from relattr_viz.features.efficientnet import (
    EfficientNetLite0,
    EfficientNetLite0Extractor,
    load_imagenet_state_dict,
)
from relattr_viz.features.preprocess import preprocess_batch

__all__ = [
    "Progress",
    "TrainSettings",
    "card_path",
    "context_pair_accuracy",
    "pairwise_accuracy",
    "train_attributes",
]

Progress = Callable[[str, int, int], None]
RANKER_CHOICES = ("linear", "context", "both")


def card_path(out: Path) -> Path:
    """Where the model card of ``out`` goes: ``<stem>.card.json`` beside it."""
    out = Path(out)
    return out.with_name(out.stem + ".card.json")


def pairwise_accuracy(
    scores: NDArray[np.floating[Any]], category_idx: NDArray[np.int64], table: NDArray[np.int64]
) -> tuple[list[float], list[int]]:
    """Per-attribute accuracy over all pairs of different strength; returns (accuracies, pair counts)."""
    accs: list[float] = []
    counts: list[int] = []
    for j in range(table.shape[0]):
        hi, lo = attribute_pairs(category_idx, table[j])
        d = scores[hi, j] - scores[lo, j]
        accs.append(float(((d > 0).sum() + 0.5 * (d == 0).sum()) / max(1, len(d))))
        counts.append(len(d))
    return accs, counts


def context_pair_accuracy(
    set_scores: NDArray[np.floating[Any]], set_categories: NDArray[np.int64], table: NDArray[np.int64]
) -> tuple[list[float], list[int]]:
    """Accuracy over ordered pairs within sets: ``(S, L, M)`` scores, ``(S, L)`` category indices."""
    accs: list[float] = []
    counts: list[int] = []
    for j in range(table.shape[0]):
        t = table[j][set_categories]  # (S, L)
        mask = t[:, :, None] > t[:, None, :]
        d = set_scores[:, :, None, j] - set_scores[:, None, :, j]
        n = int(mask.sum())
        good = float((d[mask] > 0).sum() + 0.5 * (d[mask] == 0).sum())
        accs.append(good / max(1, n))
        counts.append(n)
    return accs, counts


def _split(
    dataset: OsrDataset,
    kept: list[int],
    rng: np.random.Generator,
    train_per_category: int,
    test_per_category: int | None,
) -> tuple[NDArray[np.int64], NDArray[np.int64], str]:
    """Indices (into ``kept``) of training and held-out images, and a description of the split."""
    cats = dataset.category_index()[kept]
    splits = np.array([dataset.images[i].split for i in kept])
    course = bool(np.isin(splits, ["train", "test"]).all())
    train: list[int] = []
    test: list[int] = []
    for c in range(len(dataset.categories)):
        idx = np.nonzero(cats == c)[0]
        if course:
            tr = idx[splits[idx] == "train"]
            te = idx[splits[idx] == "test"]
            if len(tr) > train_per_category:
                tr = np.sort(rng.choice(tr, train_per_category, replace=False))
        else:
            perm = rng.permutation(idx)
            tr, te = np.sort(perm[:train_per_category]), np.sort(perm[train_per_category:])
        if test_per_category is not None and len(te) > test_per_category:
            te = np.sort(rng.choice(te, test_per_category, replace=False))
        train.extend(tr.tolist())
        test.extend(te.tolist())
    if course:
        desc = (
            "course split of the 15-Scene copy: train/ for training (at most "
            f"{train_per_category} per category), test/ held out"
        )
    else:
        desc = f"seeded random split per category: {train_per_category} for training, the rest held out"
    if test_per_category is not None:
        desc += f"; held-out capped at {test_per_category} per category (seeded)"
    return np.array(train, dtype=np.int64), np.array(test, dtype=np.int64), desc


def _fit_linear(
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
    t = torch.from_numpy(table.T[cats].astype(np.float32))  # (n, M) category-level strengths
    mask = (t[:, None, :] > t[None, :, :]).float()  # (n, n, M): row image stronger than column image
    weight = mask / mask.sum(dim=(0, 1)).clamp(min=1)  # each attribute's pairs weigh 1 in total
    opt = torch.optim.Adam(model.parameters(), lr=s.linear_lr)
    for _ in range(s.linear_steps):
        opt.zero_grad()
        out = model(z)
        diff = out[:, None, :] - out[None, :, :]
        loss = (F.softplus(-diff) * weight).sum() + s.linear_l2 * sum((w**2).sum() for w in weights)
        loss.backward()  # type: ignore[no-untyped-call]
        opt.step()
    return model


def _fit_absolute(z: torch.Tensor, cats: NDArray[np.int64], k: int, s: TrainSettings) -> AbsoluteHead:
    model = AbsoluteHead(z.shape[1], k)
    target = torch.from_numpy(cats)
    opt = torch.optim.Adam(model.parameters(), lr=0.01)
    for _ in range(s.absolute_steps):
        opt.zero_grad()
        loss = F.cross_entropy(model(z), target) + s.absolute_l2 * (model.fc.weight**2).sum()
        loss.backward()  # type: ignore[no-untyped-call]
        opt.step()
    return model


def _sample_sets(rng: np.random.Generator, n_items: int, n_sets: int, size: int) -> NDArray[np.int64]:
    """``(n_sets, size)`` indices, distinct within each set."""
    keys = rng.random((n_sets, n_items))
    return np.argsort(keys, axis=1)[:, :size].astype(np.int64)


def _set_loss(scores: torch.Tensor, strengths: torch.Tensor) -> torch.Tensor:
    mask = strengths[:, :, None, :] > strengths[:, None, :, :]
    diff = scores[:, :, None, :] - scores[:, None, :, :]
    return (F.softplus(-diff) * mask).sum() / mask.sum().clamp(min=1)


def _fit_context(
    z: torch.Tensor,
    cats: NDArray[np.int64],
    table: NDArray[np.int64],
    init: LinearRanker,
    s: TrainSettings,
    rng: np.random.Generator,
    progress: Progress | None,
) -> ContextRanker:
    m = table.shape[0]
    model = ContextRanker(
        z.shape[1],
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
    strengths = torch.from_numpy(table.T[cats].astype(np.float32))  # (n, M)
    trainable = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(trainable, lr=s.context_lr, weight_decay=s.context_weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, s.context_steps))
    model.train()
    for step in range(s.context_steps):
        idx = torch.from_numpy(_sample_sets(rng, len(z), s.context_batch, s.set_size))
        opt.zero_grad()
        loss = _set_loss(model(z[idx]), strengths[idx])
        loss.backward()  # type: ignore[no-untyped-call]
        opt.step()
        sched.step()
        if progress is not None and (step + 1) % 100 == 0:
            progress("train-context", step + 1, s.context_steps)
    model.eval()
    return model


def _finetune_backbone(
    arrays: list[NDArray[np.uint8]],
    cats: NDArray[np.int64],
    table: NDArray[np.int64],
    s: TrainSettings,
    rng: np.random.Generator,
    progress: Progress | None,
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
    to_t = EfficientNetLite0Extractor(device="cpu").to_tensor
    squares = preprocess_batch(arrays, EfficientNetLite0Extractor.input_size)
    cached: list[torch.Tensor] = []
    with torch.inference_mode():
        for flip in (False, True):
            for start in range(0, len(squares), 32):
                sq = squares[start : start + 32]
                if flip:
                    sq = np.ascontiguousarray(sq[:, :, ::-1])
                cached.append(net.trunk(to_t(sq), k).clone())
    acts = torch.cat(cached).clone()  # (2n, C, h, w): originals, then mirrors
    n = len(squares)
    for p in net.parameters():
        p.requires_grad_(False)
    trainable = [*net._blocks[k:].parameters(), *net._conv_head.parameters(), *net._bn1.parameters()]
    for p in trainable:
        p.requires_grad_(True)
    head = LinearRanker(EfficientNetLite0.feature_dim, table.shape[0])
    opt = torch.optim.AdamW(
        [{"params": trainable, "lr": s.finetune_lr}, {"params": head.parameters(), "lr": 1e-2}],
        weight_decay=1e-4,
    )
    strengths = torch.from_numpy(table.T[cats].astype(np.float32))
    steps = max(1, s.finetune_epochs * n // s.finetune_batch)
    for step in range(steps):
        idx = rng.choice(n, size=min(s.finetune_batch, n), replace=False)
        flips = rng.integers(0, 2, size=len(idx))
        a = acts[torch.from_numpy(idx + n * flips)]
        opt.zero_grad()
        f = net.top(a, k)
        z = (f - f.mean(0).detach()) / (f.std(0).detach() + 1e-3)
        out = head(z)
        t = strengths[torch.from_numpy(idx)]
        mask = (t[:, None, :] > t[None, :, :]).float()
        diff = out[:, None, :] - out[None, :, :]
        loss = (F.softplus(-diff) * mask).sum() / mask.sum().clamp(min=1)
        loss.backward()  # type: ignore[no-untyped-call]
        opt.step()
        if progress is not None and (step + 1) % 10 == 0:
            progress("finetune", step + 1, steps)
    return {
        name: v.detach().to(torch.float16).clone()
        for name, v in net.state_dict().items()
        if not name.startswith("_fc.") and not name.endswith("num_batches_tracked")
    }


def _check_orderable(
    cats_tr: NDArray[np.int64],
    cats_te: NDArray[np.int64],
    table: NDArray[np.int64],
    orderings: Orderings,
    dataset: OsrDataset,
) -> None:
    """Refuse data on which no attribute can be learned or measured (e.g. one category only).

    A pair teaches (or tests) an attribute only when its two images' categories differ in
    strength; with none, training would write a model that orders nothing, with accuracy 0.
    """
    for what, cats in (("training", cats_tr), ("held-out", cats_te)):
        if not any(len(attribute_pairs(cats, row)[0]) for row in table):
            present = sorted({dataset.categories[c] for c in np.unique(cats).tolist()})
            raise DatasetError(
                f"the {what} images come from {len(present)} OSR categor"
                f"{'y' if len(present) == 1 else 'ies'} ({', '.join(present)}), which no attribute "
                f"of {', '.join(orderings.attribute_names)} tells apart: nothing can be ordered; "
                "relative attributes need images of categories of different strength",
                dataset.root,
            )


def _extract_all(
    ext: FeatureExtractor, images: list[NDArray[np.uint8]], progress: Progress | None, stage: str
) -> NDArray[np.float32]:
    """Features of every image, in batches of 64, with progress."""
    feats = np.zeros((len(images), ext.dim), dtype=np.float32)
    batch = 64
    for start in range(0, len(images), batch):
        feats[start : start + batch] = ext.extract(images[start : start + batch])
        if progress is not None:
            progress(stage, min(start + batch, len(images)), len(images))
    return feats


def _half(sd: dict[str, torch.Tensor], prefix: str) -> dict[str, torch.Tensor]:
    return {prefix + k: v.detach().to(torch.float16) for k, v in sd.items()}


def train_attributes(
    osr_dir: Path,
    features: str,
    ranker: str,
    out: Path,
    seed: int = 0,
    train_per_category: int = 100,
    test_per_category: int | None = None,
    orderings_csv: Path | None = None,
    settings: TrainSettings | None = None,
    device: str | None = None,
    extractor: FeatureExtractor | None = None,
    progress: Progress | None = None,
    force: bool = False,
) -> Path:
    """Train on OSR, write ``out`` (safetensors) and ``<stem>.card.json``; returns ``out``.

    ``extractor`` lets a caller pass an already-built extractor (its ``name`` must be ``features``).
    """
    t0 = time.time()
    s = settings or TrainSettings()
    if ranker not in RANKER_CHOICES:
        raise ConfigError(f"ranker must be one of {list(RANKER_CHOICES)}, got {ranker!r}")
    if train_per_category < 2:
        raise ConfigError(f"train_per_category must be at least 2, got {train_per_category}")
    out = check_output_path(Path(out), force=force)
    card = check_output_path(card_path(out), force=force)
    inputs = [("OSR folder", Path(osr_dir))]
    if orderings_csv is not None:
        inputs.append(("orderings CSV", Path(orderings_csv)))
    check_distinct([("model file", out), ("model card", card)], inputs)
    ext = extractor if extractor is not None else get_extractor(features, device=device)
    if ext.name != features:
        raise ConfigError(f"extractor {ext.name!r} does not match features={features!r}")
    orderings = load_orderings_csv(orderings_csv) if orderings_csv is not None else Orderings.default()
    if orderings.categories != OSR_CATEGORIES:
        raise DatasetError("the orderings CSV must cover all 8 OSR categories", orderings_csv)
    table = orderings.table
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)

    dataset = read_osr(Path(osr_dir))
    # Choose the split on file names first, so only the images used are read and featurised.
    all_idx = list(range(len(dataset.images)))
    tr_all, te_all, split_desc = _split(dataset, all_idx, rng, train_per_category, test_per_category)
    use = np.concatenate([tr_all, te_all])
    arrays, kept_local, skipped = load_images([dataset.images[i] for i in use], progress)
    kept = use[np.array(kept_local, dtype=np.int64)] if kept_local else np.zeros(0, dtype=np.int64)
    is_train = np.isin(kept, tr_all)
    cats_all = dataset.category_index()[kept]
    tr, te = np.nonzero(is_train)[0], np.nonzero(~is_train)[0]
    if len(tr) < 2 or len(te) < 2:
        raise DatasetError("too few readable images for a training and a held-out set", dataset.root)
    _check_orderable(cats_all[tr], cats_all[te], table, orderings, dataset)

    backbone: dict[str, torch.Tensor] = {}
    if s.finetune_epochs > 0:
        if features != "efficientnet-lite0":
            raise ConfigError(f"only efficientnet-lite0 can be fine-tuned, not {features!r}")
        backbone = _finetune_backbone([arrays[i] for i in tr], cats_all[tr], table, s, rng, progress)
        ext = EfficientNetLite0Extractor(device=device, state_dict=backbone)

    copies: list[NDArray[np.uint8]] = []
    for round_ in augmented_copies([arrays[i] for i in tr], s.augment_copies, rng):
        copies.extend(round_)
    feats = _extract_all(ext, arrays, progress, "features")
    feats_aug = _extract_all(ext, copies, progress, "features-augmented")
    del arrays, copies

    x_orig = torch.from_numpy(feats[tr])
    mean = x_orig.mean(0)
    std = x_orig.std(0).clamp(min=1e-6 * float(x_orig.std()) + 1e-12)
    # the training pool: the originals, then each round of photometric copies (same categories)
    x_tr = torch.cat([x_orig, torch.from_numpy(feats_aug)])
    z_tr = (x_tr - mean) / std
    cats_tr = np.tile(cats_all[tr], 1 + s.augment_copies)
    cats_te = cats_all[te]

    linear = _fit_linear(z_tr, cats_tr, table, s)
    if progress is not None:
        progress("train-linear", 1, 1)
    absolute = _fit_absolute(z_tr, cats_tr, len(dataset.categories), s)
    context = _fit_context(z_tr, cats_tr, table, linear, s, rng, progress) if ranker != "linear" else None

    tensors: dict[str, torch.Tensor] = {"norm.mean": mean.float(), "norm.std": std.float()}
    tensors.update(_half(linear.state_dict(), "linear."))
    tensors.update(_half(absolute.state_dict(), "absolute."))
    tensors.update({"backbone." + k: v for k, v in backbone.items()})
    rankers = ["linear"]
    if context is not None:
        tensors.update(_half(context.state_dict(), "context."))
        rankers.append("context")
    meta = {
        "feature_name": ext.name,
        "feature_dim": str(ext.dim),
        "feature_fingerprint": ext.fingerprint,
        "attribute_names": json.dumps(list(orderings.attribute_names)),
        "scene_categories": json.dumps(list(dataset.categories)),
        "rankers": json.dumps(rankers),
        "linear_hidden": str(s.linear_hidden),
        "context_config": json.dumps(
            {
                "hidden": s.context_hidden,
                "layers": s.context_layers,
                "heads": s.context_heads,
                "base_hidden": s.linear_hidden,
            }
        ),
        "backbone": "fine-tuned" if backbone else "pretrained",
        "orderings_source": orderings.source,
        "trained_on": str(dataset.root),
        "seed": str(seed),
    }
    sha = save_model(out, tensors, meta, force=force)

    # Evaluate the stored weights on the held-out images.
    model: AttributeModel = load_model(out, device="cpu")
    scores_te, probs_te = model.heads_from_features(feats[te])
    accuracy: dict[str, Any] = {}
    accs, counts = pairwise_accuracy(scores_te, cats_te, table)
    accuracy["linear"] = _acc_entry(orderings.attribute_names, accs, counts, "all held-out pairs")
    eval_rng = np.random.default_rng(seed + 1)
    sets = _sample_sets(eval_rng, len(te), s.eval_sets, s.set_size)
    set_cats = cats_te[sets]
    accs_l, counts_l = context_pair_accuracy(scores_te[sets], set_cats, table)
    accuracy["linear_on_sets"] = _acc_entry(
        orderings.attribute_names, accs_l, counts_l, f"{s.eval_sets} held-out sets of {s.set_size}"
    )
    if model.has_context:
        set_scores = model.context_scores(feats[te][sets])
        accs_c, counts_c = context_pair_accuracy(set_scores, set_cats, table)
        accuracy["context"] = _acc_entry(
            orderings.attribute_names, accs_c, counts_c, f"{s.eval_sets} held-out sets of {s.set_size}"
        )
    accuracy["absolute_top1"] = float((probs_te.argmax(1) == cats_te).mean())
    best = (
        "context"
        if "context" in accuracy
        and (accuracy["context"]["mean_accuracy"] >= accuracy["linear"]["mean_accuracy"])
        else "linear"
    )

    counts_by_cat = {
        c: {"train": int((cats_all[tr] == k).sum()), "test": int((cats_te == k).sum())}
        for k, c in enumerate(dataset.categories)
    }
    card_doc: dict[str, Any] = {
        "model_file": out.name,
        "sha256": sha,
        "feature_name": ext.name,
        "feature_fingerprint": ext.fingerprint,
        "rankers": rankers,
        "backbone": meta["backbone"],
        "attribute_names": list(orderings.attribute_names),
        "scene_categories": list(dataset.categories),
        "orderings_source": orderings.source,
        "data": {
            "folder": str(dataset.root),
            "layout": dataset.layout,
            "images_found": len(dataset.images),
            "images_used": len(kept),
            "skipped_unreadable": len(skipped),
            "skipped_files": [str(p) for p in skipped[:20]],
        },
        "split": {
            "description": split_desc,
            "seed": seed,
            "train_images": len(tr),
            "test_images": len(te),
            "per_category": counts_by_cat,
        },
        "settings": {
            **s.__dict__,
            "ranker": ranker,
            "seed": seed,
            "train_per_category": train_per_category,
            "test_per_category": test_per_category,
        },
        "evaluation": (
            "pairwise accuracy on held-out images of different category-level strength (ties "
            "excluded; equal scores count 1/2). linear: all held-out pairs. context and "
            f"linear_on_sets: ordered pairs within {s.eval_sets} random held-out sets of {s.set_size} "
            f"images (seed {seed + 1}). Heads evaluated as stored (float16)."
        ),
        "accuracy": accuracy,
        "mean_accuracy": accuracy[best]["mean_accuracy"],
        "mean_accuracy_ranker": best,
        "train_seconds": round(time.time() - t0, 1),
    }
    with atomic_write(card, force=force) as fh:
        fh.write((json.dumps(card_doc, indent=2) + "\n").encode())
    return out


def _acc_entry(names: tuple[str, ...], accs: list[float], counts: list[int], protocol: str) -> dict[str, Any]:
    return {
        "protocol": protocol,
        "per_attribute": {n: round(a, 5) for n, a in zip(names, accs, strict=True)},
        "pairs": {n: c for n, c in zip(names, counts, strict=True)},
        "mean_accuracy": round(float(np.mean(accs)), 5),
    }
