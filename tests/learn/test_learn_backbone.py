"""Backbones: torchvision's ResNet18 names, strict weight loading, EfficientNet normalisation, the cache."""

from __future__ import annotations

import pytest
import torch

from forceopt.errors import ForceoptError
from learn.backbone import Backbone, EfficientNetLite0, ResNet18
from learn.config import BackboneConfig
from learn.data import load_frame
from learn.features import FeatureCache


def test_resnet18_has_torchvisions_keys_and_loads_a_weight_file_strictly(tmp_path, backbone):
    net = backbone.net
    assert sum(p.numel() for p in net.parameters()) == 11_689_512
    sd = net.state_dict()
    assert len(sd) == 122 and "layer2.0.downsample.1.running_var" in sd and "fc.weight" in sd
    torch.manual_seed(5)
    other = ResNet18()
    torch.save(other.state_dict(), tmp_path / "w.pth")
    loaded = Backbone(BackboneConfig(weights=str(tmp_path / "w.pth")))
    assert all(torch.equal(loaded.net.state_dict()[k], other.state_dict()[k]) for k in sd)
    assert loaded.digest != backbone.digest
    bad = dict(other.state_dict())
    bad.pop("fc.bias")
    torch.save(bad, tmp_path / "bad.pth")
    with pytest.raises(ForceoptError, match="not a torchvision resnet18"):
        Backbone(BackboneConfig(weights=str(tmp_path / "bad.pth")))


def test_efficientnet_expects_tflite_normalisation(train_ds):
    """The stem BN's running means are closer to the stem outputs under (255x − 127)/128 than under
    ImageNet mean/std (median over channels, in running-sd units)."""
    net = EfficientNetLite0().net
    x = torch.stack([load_frame(p, 224) for p in train_ds.frame_paths[::4]])
    score = {}
    for name, fn in (("tflite", EfficientNetLite0.normalize), ("imagenet", ResNet18.normalize)):
        with torch.no_grad():
            y = net._conv_stem(fn(x))
        rv = net._bn0.running_var
        ok = rv > 1e-3
        score[name] = float(((y.mean((0, 2, 3)) - net._bn0.running_mean) / rv.sqrt())[ok].abs().median())
    assert score["tflite"] < 0.6 * score["imagenet"], score


def test_feature_cache_is_resumable_and_keyed_by_weights(tmp_path, train_ds, backbone):
    paths = train_ds.frame_paths[:6]
    cache = FeatureCache(backbone, 224, tmp_path)
    a = cache.features(paths, progress=False)
    assert a.dtype == torch.float16 and a.shape == (6, 512, 7, 7)
    files = sorted(cache.dir.glob("*.npy"))
    assert len(files) == 6
    files[2].unlink()
    mtimes = {f: f.stat().st_mtime_ns for f in files if f.exists()}
    b = cache.features(paths, progress=False)
    assert torch.equal(a, b)
    assert all(f.stat().st_mtime_ns == m for f, m in mtimes.items())  # only the missing one recomputed
    direct = backbone.features(torch.stack([load_frame(p, 224) for p in paths])).half()
    assert torch.equal(direct, a)
    other = FeatureCache(Backbone(BackboneConfig(seed=1)), 224, tmp_path)
    assert other.dir != cache.dir


def test_uncached_features_match_the_cache_and_jitter_changes_them(train_ds, backbone, train_table):
    from learn.data import ClipDataset, collate
    from learn.features import batch_features

    ds = ClipDataset(None, "train", objects=train_ds.objects)
    b = collate([ds[0], ds[40]])
    plain = batch_features(backbone, None, b)
    cached = batch_features(backbone, train_table, b)
    assert cached.dtype == train_table.dtype  # the cache's float16: the model converts it
    assert torch.allclose(plain, cached.float(), rtol=2e-3, atol=2e-3)
    torch.manual_seed(0)
    jittered = batch_features(backbone, None, b, jitter=0.05)
    assert not torch.allclose(jittered, plain, atol=1e-3)


def test_a_finer_resnet18_stage_is_the_same_network_cut_earlier():
    x = torch.rand(2, 3, 224, 224)
    full = Backbone(BackboneConfig(name="resnet18"))
    for layer, (c, side) in {2: (128, 28), 3: (256, 14)}.items():
        b = Backbone(BackboneConfig(name="resnet18", layer=layer))
        f = b.features(x)
        assert f.shape == (2, c, side, side) and b.channels == c and b.spatial(224) == side ** 2
        assert b.digest == full.digest  # the same weights
        assert b.preprocessing(224) != full.preprocessing(224)  # ... in another cache
        net = full.net
        ref = net.features(net.normalize(x), layer)
        assert torch.equal(f, ref)
    with pytest.raises(ForceoptError, match="layer"):
        BackboneConfig(name="efficientnet_lite0", layer=3)
    with pytest.raises(ForceoptError, match="layer"):
        BackboneConfig(layer=5)


def test_the_silhouette_moments_follow_the_object_to_a_fraction_of_a_pixel():
    b = Backbone(BackboneConfig(name="moments"))
    assert b.channels == 10 and b.spatial(224) == 1

    def frame(x0: float) -> torch.Tensor:  # a blue box on white, its left edge at x0 px (anti-aliased)
        img = torch.ones(1, 3, 224, 224)
        i, frac = int(x0), x0 - int(x0)
        img[:, :, 90:130, i + 1:i + 24] = torch.tensor([0.1, 0.1, 0.6])[:, None, None]
        img[:, :, 90:130, i] = 1 - (1 - frac) * (1 - torch.tensor([0.1, 0.1, 0.6]))[:, None]
        img[:, :, 90:130, i + 24] = 1 - frac * (1 - torch.tensor([0.1, 0.1, 0.6]))[:, None]
        return img

    f = torch.cat([b.features(frame(60 + 0.25 * k)) for k in range(5)])[:, :, 0, 0].double()
    # the centroid moves by 0.25 px per step, in [−1, 1] units of the 224 px image (2 / 223 per px), to
    # 0.05 px: the mask's 0.05 offset bends an edge pixel's weight by ≤ 0.05 of 40 rows × 2 edges, ~12 px
    # from the centroid, against a mass of 40 × 23 × 0.73
    px = (f[:, 1] - f[0, 1]) * 223 / 2
    assert torch.allclose(px, 0.25 * torch.arange(5, dtype=torch.float64), atol=0.05)
    assert torch.allclose(f[:, 2], f[:1, 2].expand(5), atol=1e-6)  # ... and not up or down
    assert torch.allclose(f[:, 0], f[:1, 0].expand(5), atol=6e-3)  # the same mass, to the offset's 80 × 0.05 / 670
