"""Shared fixtures: the demo dataset's splits, cached features of a random ResNet18 (cache in a temp dir)."""

from __future__ import annotations

import pytest
import torch

from learn.backbone import Backbone
from learn.config import preset
from learn.data import ClipDataset, collate
from learn.features import FeatureCache


@pytest.fixture(scope="session")
def feature_cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("features")


@pytest.fixture(scope="session")
def train_ds():
    return ClipDataset(None, "train", preset("tiny").data, load_frames=False)


@pytest.fixture(scope="session")
def backbone():
    return Backbone(preset("tiny").backbone)


@pytest.fixture(scope="session")
def train_table(train_ds, backbone, feature_cache_dir):
    return FeatureCache(backbone, 224, feature_cache_dir).features(train_ds.frame_paths, progress=False)


@pytest.fixture()
def mixed_batch(train_ds):
    """Two clips of each demo object."""
    names = train_ds.object_names()
    idx = [i for i, n in enumerate(names) if n == names[0]][:2] + [i for i, n in enumerate(names) if n != names[0]][:2]
    torch.manual_seed(0)
    return collate([train_ds[i] for i in idx])
