"""A model file's parts: its metadata and tensors checked against each other and built as the
modules that :class:`~relattr_viz.attributes.model.AttributeModel` runs (the layout is
:mod:`relattr_viz.attributes.model_file`'s).

Every size the header gives is bounded, and every tensor's shape checked against it, before a
module is built, so that a crafted header cannot make loading allocate without bound.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import torch

from relattr_viz.attributes.rankers import AbsoluteHead, ContextRanker, FeatureNorm, LinearRanker
from relattr_viz.codes import CodeFits, codes_from_tensors
from relattr_viz.errors import ModelError
from relattr_viz.features import FEATURE_DIMS
from relattr_viz.limits import ascii_number, brief

__all__ = ["ModelParts", "parse_model"]

# Bounds on the sizes a header may give, checked (with the tensors' shapes) before any module is
# built, so that a crafted header cannot make loading allocate without bound.
_MAX_ATTRIBUTES = 64
_MAX_CATEGORIES = 1024
_MAX_UNITS = 65_536  # hidden units of a head or of the context ranker
_MAX_LAYERS = 64
_MAX_HEADS = 1024
_MAX_SEED = 2**63 - 1


@dataclass(frozen=True)
class ModelParts:
    """What a model file holds, checked against its header and built as modules (on the CPU)."""

    feature_name: str
    feature_dim: int
    attribute_names: tuple[str, ...]
    scene_categories: tuple[str, ...]
    rankers: tuple[str, ...]
    norm: FeatureNorm
    linear: LinearRanker
    absolute: AbsoluteHead
    context: ContextRanker | None
    backbone: str  # "pretrained" or "fine-tuned"
    backbone_state: dict[str, torch.Tensor]  # the fine-tuned backbone's weights (empty: pretrained)
    #: codes fit on the OSR training images (``fits`` empty: the file holds none)
    code_fits: CodeFits | None = None
    #: the seed training used (metadata ``seed``; None: the file does not say)
    seed: int | None = None


def parse_model(metadata: Mapping[str, str], tensors: Mapping[str, torch.Tensor], path: Path) -> ModelParts:
    """The parts of a model from its metadata and tensors; :class:`ModelError` names the first
    problem. Every shape is checked against the header before a module is built (nothing is
    allocated for sizes that only the header claims)."""
    feature_name, d = _feature(metadata, path)
    attribute_names = _json_list(metadata, "attribute_names", path, _MAX_ATTRIBUTES)
    scene_categories = _json_list(metadata, "scene_categories", path)
    rankers = _json_list(metadata, "rankers", path)
    if "linear" not in rankers or not set(rankers) <= {"linear", "context"}:
        raise ModelError(
            f"metadata 'rankers' must hold 'linear' and optionally 'context', got {rankers}", path
        )
    m, k = len(attribute_names), len(scene_categories)
    norm, linear, absolute = _heads(metadata, tensors, (d, m, k), path)
    context = _context(metadata, tensors, "context" in rankers, (d, m), path)
    backbone, backbone_state = _backbone(metadata, tensors, feature_name, path)
    code_fits = _code_fits(metadata, tensors, d, path)
    seed = _bounded_int(metadata["seed"], "seed", 0, _MAX_SEED, path) if "seed" in metadata else None
    return ModelParts(
        feature_name=feature_name,
        feature_dim=d,
        attribute_names=attribute_names,
        scene_categories=scene_categories,
        rankers=rankers,
        norm=norm,
        linear=linear,
        absolute=absolute,
        context=context,
        backbone=backbone,
        backbone_state=backbone_state,
        code_fits=code_fits,
        seed=seed,
    )


def _code_fits(meta: Mapping[str, str], tensors: Mapping[str, torch.Tensor], d: int, path: Path) -> CodeFits:
    """The ``codes.*`` fits (an empty set when the file has none); their tensors and their
    ``codes`` metadata must come together, and fit features of this model's dimension."""
    arrays = {n: t.float().numpy() for n, t in tensors.items() if n.startswith("codes.")}
    if "codes" not in meta:
        if arrays:
            raise ModelError("file holds codes.* tensors but no 'codes' metadata", path)
        return CodeFits(fits={}, fit="", train_images=0, seed=0, path=path)
    fits = codes_from_tensors(meta["codes"], arrays, path)
    if any(code.feature_dim != d for code in fits.fits.values()):
        raise ModelError(f"the code fits are not of {d}-D features", path)
    return fits


def _feature(meta: Mapping[str, str], path: Path) -> tuple[str, int]:
    """The feature extractor's name and dimension, which must be a registered pair."""
    name = meta["feature_name"]
    if name not in FEATURE_DIMS:
        raise ModelError(f"unknown feature extractor {name!r}; expected one of {sorted(FEATURE_DIMS)}", path)
    try:
        dim = int(meta["feature_dim"])
    except ValueError:
        raise ModelError("metadata 'feature_dim' is not an integer", path) from None
    if dim != FEATURE_DIMS[name]:
        raise ModelError(f"feature_dim {dim} does not match {name} ({FEATURE_DIMS[name]})", path)
    return name, dim


def _heads(
    meta: Mapping[str, str], tensors: Mapping[str, torch.Tensor], sizes: tuple[int, int, int], path: Path
) -> tuple[FeatureNorm, LinearRanker, AbsoluteHead]:
    """The feature normalisation, the per-image ranker and the scene classifier."""
    d, m, k = sizes
    hidden = _bounded_int(meta.get("linear_hidden", "0"), "linear_hidden", 0, _MAX_UNITS, path)
    mean = _expect(tensors, "norm.mean", (d,), path)
    std = _expect(tensors, "norm.std", (d,), path)
    if not bool((std > 0).all()):
        raise ModelError("tensor 'norm.std' must be positive", path)
    head = {"linear.fc.weight": (m, hidden or d), "linear.fc.bias": (m,)}
    if hidden:
        head |= {"linear.hidden_fc.weight": (hidden, d), "linear.hidden_fc.bias": (hidden,)}
    head |= {"absolute.fc.weight": (k, d), "absolute.fc.bias": (k,)}
    checked = {name: _expect(tensors, name, shape, path) for name, shape in head.items()}
    norm = FeatureNorm(d)
    norm.mean.data, norm.std.data = mean, std
    linear = LinearRanker(d, m, hidden)
    if linear.hidden_fc is not None:
        linear.hidden_fc.weight.data = checked["linear.hidden_fc.weight"]
        linear.hidden_fc.bias.data = checked["linear.hidden_fc.bias"]
    linear.fc.weight.data = checked["linear.fc.weight"]
    linear.fc.bias.data = checked["linear.fc.bias"]
    absolute = AbsoluteHead(d, k)
    absolute.fc.weight.data = checked["absolute.fc.weight"]
    absolute.fc.bias.data = checked["absolute.fc.bias"]
    return norm, linear, absolute


def _context(
    meta: Mapping[str, str],
    tensors: Mapping[str, torch.Tensor],
    listed: bool,
    sizes: tuple[int, int],
    path: Path,
) -> ContextRanker | None:
    """The context ranker when ``rankers`` lists it (``listed``); its tensors otherwise refused."""
    d, m = sizes
    ctx = {n[len("context.") :]: t.float() for n, t in tensors.items() if n.startswith("context.")}
    if not listed:
        if ctx:
            raise ModelError("file holds context.* tensors but 'rankers' does not list 'context'", path)
        return None
    cfg = _context_settings(meta, path)
    _check_context_shapes(ctx, d, m, cfg, path)
    context = ContextRanker(d, m, **cfg)
    try:
        context.load_state_dict(ctx, strict=True)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()
        raise ModelError(f"context ranker tensors do not fit: {' '.join(first[:3])}", path) from exc
    for n, t in ctx.items():
        if not torch.isfinite(t).all():
            raise ModelError(f"tensor 'context.{n}' holds non-finite values", path)
    return context


def _backbone(
    meta: Mapping[str, str], tensors: Mapping[str, torch.Tensor], feature_name: str, path: Path
) -> tuple[str, dict[str, torch.Tensor]]:
    """``backbone`` and the fine-tuned backbone's weights (``backbone.*``), which must agree."""
    backbone = meta["backbone"]
    state = {n[len("backbone.") :]: t for n, t in tensors.items() if n.startswith("backbone.")}
    if backbone not in ("pretrained", "fine-tuned"):
        raise ModelError(f"metadata 'backbone' must be 'pretrained' or 'fine-tuned', got {backbone!r}", path)
    if (backbone == "fine-tuned") != bool(state):
        raise ModelError("metadata 'backbone' disagrees with the backbone.* tensors present", path)
    if state and feature_name != "efficientnet-lite0":
        raise ModelError("only efficientnet-lite0 backbones can be fine-tuned", path)
    return backbone, state


def _json_list(meta: Mapping[str, str], key: str, path: Path, most: int = _MAX_CATEGORIES) -> tuple[str, ...]:
    try:
        value = json.loads(meta[key])
    except (json.JSONDecodeError, RecursionError) as exc:
        raise ModelError(f"metadata {key!r} is not JSON: {exc}", path) from exc
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value) or not value:
        raise ModelError(f"metadata {key!r} must be a non-empty JSON list of strings", path)
    if len(value) > most:
        raise ModelError(f"metadata {key!r} lists {len(value)} names, more than the {most} allowed", path)
    return tuple(value)


def _bounded_int(value: object, key: str, low: int, high: int, path: Path) -> int:
    """An integer header value in ``low..high``; ModelError naming the key otherwise."""
    if isinstance(value, bool) or not isinstance(value, int | str):
        raise ModelError(f"metadata {key!r} must be an integer, got {value!r}"[:200], path)
    # a text in ASCII digits only (int() would also take " 12", "1_2" and full-width digits)
    number = value if isinstance(value, int) else ascii_number(value)
    if number is None:
        raise ModelError(f"metadata {key!r} is not an integer: {brief(str(value))}", path)
    if not low <= number <= high:
        raise ModelError(f"metadata {key!r} = {number} is outside {low}..{high}", path)
    return number


def _context_settings(meta: Mapping[str, str], path: Path) -> dict[str, int]:
    """The context ranker's sizes from ``context_config``, each within its bound."""
    try:
        cfg = json.loads(meta["context_config"])
    except (json.JSONDecodeError, RecursionError) as exc:
        raise ModelError(f"metadata 'context_config' is invalid: {exc}", path) from exc
    if not isinstance(cfg, dict):
        raise ModelError("metadata 'context_config' must be a JSON object", path)
    try:
        out = {
            "hidden": _bounded_int(cfg["hidden"], "context_config.hidden", 1, _MAX_UNITS, path),
            "layers": _bounded_int(cfg["layers"], "context_config.layers", 1, _MAX_LAYERS, path),
            "heads": _bounded_int(cfg["heads"], "context_config.heads", 1, _MAX_HEADS, path),
            "base_hidden": _bounded_int(
                cfg.get("base_hidden", 0), "context_config.base_hidden", 0, _MAX_UNITS, path
            ),
        }
    except KeyError as exc:
        raise ModelError(f"metadata 'context_config' lacks {exc}", path) from None
    if out["hidden"] % out["heads"]:
        raise ModelError(
            f"metadata 'context_config': hidden {out['hidden']} is not a multiple of heads {out['heads']}",
            path,
        )
    return out


def _check_context_shapes(
    ctx: Mapping[str, torch.Tensor], d: int, m: int, cfg: Mapping[str, int], path: Path
) -> None:
    """The context.* tensors must be exactly those of a ContextRanker of ``cfg`` (checked on the
    meta device: no memory is allocated for the sizes the header claims)."""
    try:
        with torch.device("meta"):
            probe = ContextRanker(d, m, **cfg)
    except (AssertionError, ValueError, RuntimeError) as exc:
        raise ModelError(f"metadata 'context_config' is invalid: {exc}", path) from exc
    want = {n: tuple(t.shape) for n, t in probe.state_dict().items()}
    got = {n: tuple(t.shape) for n, t in ctx.items()}
    if want != got:
        missing = sorted(set(want) - set(got))[:3]
        extra = sorted(set(got) - set(want))[:3]
        wrong = sorted(n for n in set(want) & set(got) if want[n] != got[n])[:3]
        raise ModelError(
            "context ranker tensors do not fit its context_config "
            f"(missing {missing}, unexpected {extra}, wrong shape {wrong})",
            path,
        )


def _expect(
    tensors: Mapping[str, torch.Tensor], name: str, shape: tuple[int, ...], path: Path
) -> torch.Tensor:
    if name not in tensors:
        raise ModelError(f"missing tensor {name!r}", path)
    t = tensors[name]
    if tuple(t.shape) != shape:
        raise ModelError(f"tensor {name!r} has shape {tuple(t.shape)}, expected {shape}", path)
    if not torch.isfinite(t.float()).all():
        raise ModelError(f"tensor {name!r} holds non-finite values", path)
    return t.float()
