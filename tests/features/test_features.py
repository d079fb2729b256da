"""Feature extractors: preprocessing contract, registry, GIST and EfficientNet-Lite0."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from relattr_viz.errors import ConfigError, DatasetError
from relattr_viz.features import FEATURE_DIMS, get_extractor, preprocess, preprocess_batch
from relattr_viz.features.efficientnet import EfficientNetLite0, load_imagenet_state_dict
from relattr_viz.features.gist import gabor_bank
from tests.helpers.paths import SHARED

OSR = SHARED / "data" / "osr" / "gray_15scene"


def _osr_image(category: str, split: str = "test", k: int = 0) -> np.ndarray:
    folder = OSR / split / category
    if not folder.is_dir():
        pytest.skip(f"OSR images not found at {folder} (../shared is absent)")
    img = cv2.imread(str(sorted(folder.glob("*.jpg"))[k]), cv2.IMREAD_GRAYSCALE)
    assert img is not None
    return np.asarray(img)


def test_preprocess_portrait_centre_crop() -> None:
    img = np.zeros((1616, 1232), dtype=np.uint8)
    top = (1616 - 1232) // 2
    img[top : top + 1232, :] = 200  # the centre square is uniform; the bands outside are 0
    out = preprocess(img, 224)
    assert out.shape == (224, 224) and out.dtype == np.uint8
    assert int(out.min()) == 200 and int(out.max()) == 200


def test_preprocess_landscape_and_small() -> None:
    img = np.random.default_rng(0).integers(0, 256, (100, 300), dtype=np.uint8)
    out = preprocess(img, 256)  # enlarged: still square, uint8
    assert out.shape == (256, 256) and out.dtype == np.uint8
    batch = preprocess_batch([img, img[:, :150]], 64)
    assert batch.shape == (2, 64, 64)
    assert preprocess_batch([], 64).shape == (0, 64, 64)


def test_preprocess_rejects_bad_input() -> None:
    with pytest.raises(DatasetError):
        preprocess(np.zeros((10, 10), dtype=np.float32), 32)
    with pytest.raises(DatasetError):
        preprocess(np.zeros((2, 10, 10), dtype=np.uint8), 32)
    with pytest.raises(DatasetError):
        preprocess(np.zeros((0, 10), dtype=np.uint8), 32)


def test_registry() -> None:
    with pytest.raises(ConfigError, match="unknown feature extractor"):
        get_extractor("vgg16")
    assert FEATURE_DIMS == {
        "efficientnet-lite0": 1280,
        "efficientnet-lite0-layout": 5952,
        "efficientnet-lite0-bands": 5952,
        "gist": 512,
    }


def test_gist_shape_and_determinism() -> None:
    g = get_extractor("gist", device="cpu")
    assert (g.name, g.dim, g.input_size) == ("gist", 512, 256)
    rng = np.random.default_rng(1)
    imgs = [
        rng.integers(0, 256, (300, 200), dtype=np.uint8),
        rng.integers(0, 256, (256, 256), dtype=np.uint8),
    ]
    a = g.extract(imgs)
    assert a.shape == (2, 512) and a.dtype == np.float32 and np.isfinite(a).all()
    b = g.extract(imgs[::-1])
    np.testing.assert_allclose(a[::-1], b, rtol=1e-5, atol=1e-7)  # batching does not mix images
    assert gabor_bank((8, 8, 8, 8), 320).shape == (32, 320, 320)
    assert "lmgist" in g.fingerprint


def test_gist_orientation_response() -> None:
    """Vertical stripes excite the vertical-frequency-0 filters much more than horizontal ones."""
    g = get_extractor("gist", device="cpu")
    x = np.arange(256)
    stripes = (127 + 100 * np.sin(2 * np.pi * x / 16))[None, :].repeat(256, 0).astype(np.uint8)
    f = g.extract([stripes, stripes.T.copy()]).reshape(2, 4, 8, 16).mean(axis=3)  # (img, scale, orient)
    # orientation 0 of one image behaves like orientation 4 (90 degrees) of the transposed one
    assert f[0, :, 0].sum() > 3 * f[0, :, 4].sum()
    assert f[1, :, 4].sum() > 3 * f[1, :, 0].sum()


def test_efficientnet_state_dict_matches_definition() -> None:
    sd = load_imagenet_state_dict()
    net = EfficientNetLite0()
    net.load_state_dict(sd, strict=True)  # every key and shape of the shipped weights
    assert sum(1 for k in sd if k.startswith("_blocks.") and k.endswith("_project_conv.weight")) == 16


def test_layout_features_are_mirror_invariant_and_keep_the_bands_apart() -> None:
    e = get_extractor("efficientnet-lite0-layout", device="cpu")
    assert (e.name, e.dim, e.input_size) == ("efficientnet-lite0-layout", 5952, 256)
    coast = _osr_image("Coast", "train")
    frame = np.random.default_rng(3).integers(0, 256, (1616, 1232), dtype=np.uint8)
    f = e.extract([coast, np.ascontiguousarray(coast[:, ::-1]), frame, np.ascontiguousarray(coast[::-1])])
    assert f.shape == (4, 5952) and f.dtype == np.float32 and np.isfinite(f).all()
    np.testing.assert_allclose(f[0], f[1], rtol=1e-4, atol=1e-4)  # the mirror image: same features
    # upside down, the top and bottom bands of the head's 1280 channels trade places (roughly:
    # the network is not flip-equivariant), and the bands of the coast photo differ
    head = f[:, -3 * 1280 :].reshape(4, 1280, 3)
    assert np.abs(head[0, :, 0] - head[0, :, 2]).mean() > 0.05
    d_swap = np.abs(head[3, :, 0] - head[0, :, 2]).mean()
    d_same = np.abs(head[3, :, 0] - head[0, :, 0]).mean()
    assert d_swap < d_same
    # batching does not mix images
    np.testing.assert_allclose(e.extract([frame])[0], f[2], rtol=1e-4, atol=1e-4)


def test_efficientnet_features_and_imagenet_plausibility() -> None:
    e = get_extractor("efficientnet-lite0", device="cpu")
    assert (e.name, e.dim, e.input_size) == ("efficientnet-lite0", 1280, 224)
    assert e.fingerprint.startswith("imagenet:")
    coast, mountain = _osr_image("Coast", "train"), _osr_image("Mountain", "train")
    f = e.extract([coast, mountain, np.zeros((1616, 1232), dtype=np.uint8)])
    assert f.shape == (3, 1280) and f.dtype == np.float32 and np.isfinite(f).all()
    logits = e.logits([coast, mountain])  # type: ignore[attr-defined]
    top5 = [set(np.argsort(-row)[:5].tolist()) for row in logits]
    # ImageNet ids: 460 breakwater, 975 lakeside, 976 promontory, 977 sandbar, 978 seashore;
    # 970 alp, 972 cliff, 979 valley, 980 volcano.
    assert top5[0] & {460, 975, 976, 977, 978}
    assert top5[1] & {970, 972, 979, 980}
    assert torch.get_num_threads() >= 1


def test_preprocess_squash_keeps_the_whole_frame() -> None:
    img = np.zeros((1616, 1232), dtype=np.uint8)
    img[:100, :] = 255  # a bright band at the very top: the centre crop drops it, a squash keeps it
    crop = preprocess(img, 224, "crop")
    squash = preprocess(img, 224, "squash")
    assert int(crop.max()) == 0
    assert squash.shape == (224, 224) and int(squash[:10].min()) == 255 and int(squash[-10:].max()) == 0
    tiny = preprocess(np.full((56, 99), 7, dtype=np.uint8), 224, "squash")  # enlarged, both sides
    assert tiny.shape == (224, 224) and int(tiny.min()) == 7 and int(tiny.max()) == 7
    with pytest.raises(DatasetError, match="input fit"):
        preprocess(img, 224, "stretch")


def test_folded_batchnorm_gives_the_same_features() -> None:
    from relattr_viz.features.efficientnet import fold_batchnorm

    net = EfficientNetLite0()
    net.load_state_dict(load_imagenet_state_dict())
    net.eval()
    folded = fold_batchnorm(net)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in folded.modules())
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in net.modules())  # the original is untouched
    x = torch.randn(2, 3, 96, 96, generator=torch.Generator().manual_seed(0))
    with torch.inference_mode():
        a = net.layout_features(x, (7, 10, 14, 15), 3)
        b = folded.layout_features(x, (7, 10, 14, 15), 3)
    assert a.shape == b.shape == (2, 5952)
    assert float((a - b).abs().max()) <= 1e-4 * float(a.abs().max())


def test_bands_extractor_squashes_and_matches_the_unfolded_network() -> None:
    ext = get_extractor("efficientnet-lite0-bands", device="cpu")
    assert (ext.input_fit, ext.input_size, ext.dim) == ("squash", 224, FEATURE_DIMS[ext.name])
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (161, 123), dtype=np.uint8) for _ in range(3)]
    got = ext.extract(frames)
    net = EfficientNetLite0()
    net.load_state_dict(load_imagenet_state_dict())
    net.eval()
    x = torch.from_numpy(preprocess_batch(frames, 224, "squash")).float()
    x = ((x - 127.0) / 128.0).unsqueeze(1).expand(-1, 3, -1, -1)
    with torch.inference_mode():
        want = net.layout_features(x, (7, 10, 14, 15), 3).numpy()
    assert got.shape == (3, 5952)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-4 * float(np.abs(want).max()))
