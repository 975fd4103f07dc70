"""Our faster frame loading must return exactly what LeRobot's own reader returns."""

import pytest
import torch

from lerobot.datasets import dataset_reader
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from tamma_lerobot.datasets import fast_loading

from helpers import make_tiny_pointcloud_dataset

DELTA = {
    "observation.pointcloud": [-0.1, 0.0],
    "observation.state": [-0.1, 0.0],
    "action": [i / 10 for i in range(-1, 15)],
}


def items(root, n=25, episodes=None):
    ds = LeRobotDataset("local/tiny_pc", root=root, delta_timestamps=DELTA, episodes=episodes)
    return [ds[i] for i in range(0, len(ds), max(1, len(ds) // n))]


PATCHED = ("_load_hf_dataset", "_query_hf_dataset", "get_item", "_get_query_indices")


@pytest.mark.parametrize("episodes", [None, [1, 2]])
def test_fast_loading_gives_identical_items(tmp_path, monkeypatch, episodes):
    make_tiny_pointcloud_dataset(tmp_path / "ds", n_episodes=3, n_frames=20)
    assert fast_loading.install()
    cls = dataset_reader.DatasetReader
    assert all(hasattr(getattr(cls, name), "__wrapped__") for name in PATCHED)
    fast = items(tmp_path / "ds", episodes=episodes)
    for name in PATCHED:
        monkeypatch.setattr(cls, name, getattr(cls, name).__wrapped__)
    slow = items(tmp_path / "ds", episodes=episodes)
    assert len(fast) == len(slow)
    for a, b in zip(fast, slow, strict=True):
        assert sorted(a) == sorted(b)
        for k in a:
            if isinstance(a[k], torch.Tensor):
                assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape, k
                assert torch.equal(a[k], b[k]), k
            else:
                assert a[k] == b[k], k


def test_image_datasets_keep_lerobot_path():
    import datasets as hfds

    feats = hfds.Features({"observation.image": hfds.Image(), "index": hfds.Value("int64")})
    assert not fast_loading._all_numeric(feats)
    feats = hfds.Features({"x": hfds.Array2D((4, 3), "float32"), "index": hfds.Value("int64")})
    assert fast_loading._all_numeric(feats)
