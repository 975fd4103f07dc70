"""DP3 zarr <-> LeRobotDataset v3: lossless round trip and one-line errors for bad stores."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import zarr

from tamma_lerobot.datasets.dp3_zarr import (
    Dp3ZarrError,
    export_dp3_zarr,
    import_dp3_zarr,
    main,
    validate_dp3_zarr,
)

LENGTHS = (7, 12, 9)
N_POINTS = 64
H, W = 12, 16


def make_arrays(channels: int = 6, img: bool = True, depth_dtype=np.float32, lengths=LENGTHS, seed: int = 0):
    rng = np.random.default_rng(seed)
    t = sum(lengths)
    arrays = {
        "data/point_cloud": rng.normal(size=(t, N_POINTS, channels)).astype(np.float32),
        "data/state": rng.normal(size=(t, 9)).astype(np.float32),
        "data/action": rng.uniform(-1, 1, size=(t, 4)).astype(np.float32),
        "meta/episode_ends": np.cumsum(lengths).astype(np.int64),
    }
    if img:
        arrays["data/img"] = rng.integers(0, 256, size=(t, H, W, 3), dtype=np.uint8)
    if depth_dtype is not None:
        if np.dtype(depth_dtype).kind == "f":
            arrays["data/depth"] = rng.uniform(0.2, 3.0, size=(t, H, W)).astype(depth_dtype)
        else:
            arrays["data/depth"] = rng.integers(0, 65535, size=(t, H, W), dtype=depth_dtype)
    return arrays


def write_store(path: Path, arrays: dict, zarr_format: int = 2) -> Path:
    """The reference layout: chunks of 100 frames along T (tiny stores here: one chunk)."""
    group = zarr.open_group(str(path), mode="w", zarr_format=zarr_format)
    for key, value in arrays.items():
        chunks = (min(100, len(value)), *value.shape[1:])
        group.create_array(key, data=value, chunks=chunks)
    return path


def read_store(path: Path) -> dict:
    group = zarr.open_group(str(path), mode="r")
    out = {f"meta/{k}": group["meta"][k][...] for k in group["meta"].array_keys()}
    out.update({f"data/{k}": group["data"][k][...] for k in group["data"].array_keys()})
    return out


def assert_same(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for key in a:
        assert a[key].dtype == b[key].dtype, key
        assert a[key].shape == b[key].shape, key
        assert np.array_equal(a[key], b[key]), key


def check_with_lerobot(root: Path, repo_id: str, arrays: dict, camera: str = "cam") -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(repo_id, root=root)
    ends = arrays["meta/episode_ends"]
    assert ds.num_episodes == len(ends) and ds.num_frames == ends[-1] == len(ds)
    assert list(ds.meta.episodes["dataset_from_index"]) == [0, *ends[:-1].tolist()]
    assert list(ds.meta.episodes["dataset_to_index"]) == ends.tolist()
    episode_of = np.repeat(np.arange(len(ends)), np.diff(np.concatenate([[0], ends])))
    for i in range(len(ds)):
        item = ds[i]
        assert item["episode_index"].item() == episode_of[i]
        assert item["task"] == "dp3 demonstration"
        for zkey, lkey in (("data/point_cloud", "observation.pointcloud"), ("data/state", "observation.state"),
                           ("data/action", "action")):
            got = item[lkey].numpy()
            assert got.dtype == arrays[zkey].dtype and np.array_equal(got, arrays[zkey][i]), lkey
        if "data/img" in arrays:  # LeRobot returns float CHW k/255; *255 and round inverts it exactly
            img = (item[f"observation.images.{camera}"] * 255).round().byte().permute(1, 2, 0).numpy()
            assert np.array_equal(img, arrays["data/img"][i])
        if "data/depth" in arrays:
            depth = item[f"observation.depth.{camera}"].numpy()
            assert np.array_equal(depth, arrays["data/depth"][i])


def test_round_trip_rgb_cloud_img_depth(tmp_path):
    arrays = make_arrays(channels=6, img=True, depth_dtype=np.float32)
    src = write_store(tmp_path / "src.zarr", arrays, zarr_format=2)
    root = import_dp3_zarr(src, "local/dp3_rt", tmp_path / "ds")
    info = json.loads((root / "meta" / "info.json").read_text())
    feats = info["features"]
    assert feats["observation.pointcloud"]["shape"] == [N_POINTS, 6]
    assert feats["observation.pointcloud"]["names"] == ["x", "y", "z", "r", "g", "b"]
    assert feats["observation.images.cam"]["dtype"] == "image"
    assert feats["observation.depth.cam"]["dtype"] == "float32"
    assert info["fps"] == 10
    check_with_lerobot(root, "local/dp3_rt", arrays)

    out = export_dp3_zarr(root, tmp_path / "out.zarr")
    assert (out / ".zgroup").is_file()  # zarr format 2, what the reference's zarr 2.x reads
    assert_same(read_store(out), arrays)
    pc = zarr.open_group(str(out), mode="r")["data/point_cloud"]
    assert pc.metadata.zarr_format == 2 and pc.chunks == (28, N_POINTS, 6)
    meta = json.loads((out / "data" / "point_cloud" / ".zarray").read_text())
    assert meta["compressor"]["id"] == "blosc" and meta["compressor"]["cname"] == "zstd"
    attrs = zarr.open_group(str(out), mode="r").attrs["lerobot"]
    assert attrs["fps"] == 10 and attrs["tasks"] == ["dp3 demonstration"] * 3

    with pytest.raises(Dp3ZarrError, match="exists"):
        export_dp3_zarr(root, out)
    with pytest.raises(Dp3ZarrError, match=r"--camera wrist.*\(cameras: cam\)"):
        export_dp3_zarr(root, tmp_path / "other.zarr", camera="wrist")
    export_dp3_zarr(root, out, overwrite=True)
    assert_same(read_store(out), arrays)


def test_round_trip_xyz_from_zarr_v3_uint16_depth_and_extra(tmp_path):
    arrays = make_arrays(channels=3, img=False, depth_dtype=np.uint16, seed=1)
    arrays["data/full_state"] = np.random.default_rng(2).normal(size=(28, 5)).astype(np.float64)
    arrays["data/reward"] = np.arange(28, dtype=np.float32)  # 1-D (T,) extra
    src = write_store(tmp_path / "src.zarr", arrays, zarr_format=3)
    assert validate_dp3_zarr(src).zarr_format == 3
    root = import_dp3_zarr(src, "local/dp3_xyz", tmp_path / "ds", fps=20, camera_name="front")
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["fps"] == 20 and info["features"]["observation.pointcloud"]["names"] == ["x", "y", "z"]
    assert info["features"]["observation.depth.front"]["dtype"] == "uint16"
    assert info["features"]["observation.full_state"]["dtype"] == "float64"
    check_with_lerobot(root, "local/dp3_xyz", arrays, camera="front")

    out = export_dp3_zarr(root, tmp_path / "out.zarr")
    assert_same(read_store(out), arrays)


def test_cli_import_export(tmp_path, capsys):
    arrays = make_arrays(channels=3, img=False, depth_dtype=None, lengths=(5, 3))
    src = write_store(tmp_path / "src.zarr", arrays)
    assert main(["import", str(src), "--repo-id", "local/cli", "--root", str(tmp_path / "ds"),
                 "--fps", "15", "--task", "push the block"]) == 0
    text = capsys.readouterr().out
    assert "imported 2 episodes (8 frames)" in text and "data/point_cloud -> observation.pointcloud" in text
    assert main(["export", str(tmp_path / "ds"), str(tmp_path / "out.zarr")]) == 0
    text = capsys.readouterr().out
    assert "exported 2 episodes (8 frames)" in text and "meta/episode_ends" in text
    assert_same(read_store(tmp_path / "out.zarr"), arrays)
    attrs = zarr.open_group(str(tmp_path / "out.zarr"), mode="r").attrs["lerobot"]
    assert attrs["fps"] == 15 and attrs["tasks"] == ["push the block"] * 2
    # errors: exit code 2 and one line on stderr
    assert main(["import", str(tmp_path / "nope.zarr"), "--repo-id", "local/x", "--root", str(tmp_path / "d2")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("tamma-dp3-zarr: error:") and err.count("\n") == 1


def _raises_one_line(path: Path, match: str) -> Dp3ZarrError:
    with pytest.raises(Dp3ZarrError, match=match) as info:
        validate_dp3_zarr(path)
    assert "\n" not in str(info.value)
    return info.value


def test_error_missing_key(tmp_path):
    arrays = make_arrays(img=False, depth_dtype=None)
    del arrays["data/action"]
    err = _raises_one_line(write_store(tmp_path / "s.zarr", arrays), r"lacks data/action \(present: ")
    assert "data/point_cloud" in str(err) and "meta/episode_ends" in str(err)
    # the importer raises the same and leaves no dataset behind
    with pytest.raises(Dp3ZarrError, match="lacks data/action"):
        import_dp3_zarr(tmp_path / "s.zarr", "local/x", tmp_path / "ds")
    assert not (tmp_path / "ds").exists()


def test_error_length_mismatch(tmp_path):
    arrays = make_arrays(img=False, depth_dtype=None)
    arrays["data/action"] = arrays["data/action"][:-2]
    _raises_one_line(write_store(tmp_path / "a.zarr", arrays), r"episode_ends\[-1\] = 28 but data/action has 26")
    arrays = make_arrays(img=False, depth_dtype=None)
    arrays["meta/episode_ends"] = np.array([7, 19, 30], dtype=np.int64)
    _raises_one_line(write_store(tmp_path / "b.zarr", arrays), r"= 30 but data/action has 28")


def test_error_episode_ends(tmp_path):
    arrays = make_arrays(img=False, depth_dtype=None)
    arrays["meta/episode_ends"] = np.array([7, 7, 28], dtype=np.int64)
    _raises_one_line(write_store(tmp_path / "a.zarr", arrays), r"strictly increasing.*episode_ends\[1\] = 7")
    arrays["meta/episode_ends"] = np.array([0, 19, 28], dtype=np.int64)
    _raises_one_line(write_store(tmp_path / "b.zarr", arrays), r"episode_ends\[0\] = 0 is not positive")
    arrays["meta/episode_ends"] = np.array([19, 7, 28], dtype=np.int64)
    _raises_one_line(write_store(tmp_path / "c.zarr", arrays), r"strictly increasing")


def test_error_channel_count(tmp_path):
    arrays = make_arrays(channels=4, img=False, depth_dtype=None)
    _raises_one_line(write_store(tmp_path / "s.zarr", arrays), r"4 channels per point.*3 \(xyz\) or 6")


def test_error_mixed_point_counts(tmp_path):
    arrays = make_arrays(channels=3, img=False, depth_dtype=None)
    # one array per episode, written with different N
    group = zarr.open_group(str(tmp_path / "per_ep.zarr"), mode="w", zarr_format=2)
    for key, value in arrays.items():
        if key != "data/point_cloud":
            group.create_array(key, data=value)
    for i, (n_frames, n_points) in enumerate(zip(LENGTHS, (64, 32, 64), strict=True)):
        group.create_array(f"data/point_cloud/{i}", data=np.zeros((n_frames, n_points, 3), np.float32))
    _raises_one_line(tmp_path / "per_ep.zarr", r"point counts \[32, 64\].*same N")
    # a cloud array that is not (T, N, C)
    flat = dict(arrays, **{"data/point_cloud": arrays["data/point_cloud"].reshape(28, -1)})
    _raises_one_line(write_store(tmp_path / "flat.zarr", flat), r"not \(T, N, C\) with one point count")
    # a ragged object array as zarr 2.x writes it (VLenArray codec); zarr 3 cannot even open it
    import numcodecs

    path = write_store(tmp_path / "ragged.zarr", {k: v for k, v in arrays.items() if k != "data/point_cloud"})
    pc_dir = path / "data" / "point_cloud"
    pc_dir.mkdir()
    (pc_dir / ".zarray").write_text(json.dumps({
        "zarr_format": 2, "shape": [28], "chunks": [28], "dtype": "|O", "fill_value": 0, "order": "C",
        "filters": [{"id": "vlen-array", "dtype": "<f4"}], "compressor": None, "dimension_separator": ".",
    }))
    ragged = np.empty(28, dtype=object)
    for t in range(28):
        ragged[t] = np.zeros(3 * (64 if t < 7 else 32), np.float32)
    (pc_dir / "0").write_bytes(numcodecs.VLenArray("<f4").encode(ragged))
    _raises_one_line(path, r"ragged object array.*same N")


def test_error_export_mixed_point_counts(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    arrays = make_arrays(channels=3, img=False, depth_dtype=None)
    root = import_dp3_zarr(write_store(tmp_path / "s.zarr", arrays), "local/mixed", tmp_path / "ds")
    (data_file,) = sorted((root / "data").rglob("*.parquet"))
    table = pq.read_table(data_file)
    clouds = arrays["data/point_cloud"]
    rows = [clouds[t][: (32 if 7 <= t < 19 else 64)].tolist() for t in range(28)]  # episode 1 has N=32
    column = pa.array(rows, type=pa.list_(pa.list_(pa.float32())))
    i = table.schema.get_field_index("observation.pointcloud")
    table = table.set_column(i, "observation.pointcloud", column).replace_schema_metadata(None)
    pq.write_table(table, data_file)
    with pytest.raises(Dp3ZarrError, match=r"different point counts \(32, 64; from frame index 7\)") as info:
        export_dp3_zarr(root, tmp_path / "out.zarr")
    assert "\n" not in str(info.value)
    assert not (tmp_path / "out.zarr").exists() and not list(tmp_path.glob(".out.zarr.tmp-*"))


def test_error_export_missing_pointcloud(tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    feats = {"observation.state": {"dtype": "float32", "shape": (2,), "names": None},
             "action": {"dtype": "float32", "shape": (2,), "names": None}}
    ds = LeRobotDataset.create("local/nopc", fps=10, features=feats, root=tmp_path / "ds", use_videos=False)
    for _ in range(3):
        ds.add_frame({"observation.state": np.zeros(2, np.float32), "action": np.zeros(2, np.float32), "task": "t"})
    ds.save_episode()
    ds.finalize()
    with pytest.raises(Dp3ZarrError, match=r"lacks observation.pointcloud \(features: observation.state, action\)"):
        export_dp3_zarr(tmp_path / "ds", tmp_path / "out.zarr")


def test_use_videos_round_trip_is_close_not_exact(tmp_path):
    arrays = make_arrays(channels=3, img=False, depth_dtype=None)
    y, x = np.mgrid[0:32, 0:32]
    arrays["data/img"] = np.stack(
        [np.stack([(x * 4 + t) % 200, y * 6, np.full_like(x, 128)], -1) for t in range(28)]
    ).astype(np.uint8)
    root = import_dp3_zarr(write_store(tmp_path / "s.zarr", arrays), "local/vid", tmp_path / "ds", use_videos=True)
    assert json.loads((root / "meta" / "info.json").read_text())["features"]["observation.images.cam"]["dtype"] == "video"
    back = read_store(export_dp3_zarr(root, tmp_path / "out.zarr"))
    assert_same({k: v for k, v in back.items() if k != "data/img"}, {k: v for k, v in arrays.items() if k != "data/img"})
    assert back["data/img"].shape == arrays["data/img"].shape and back["data/img"].dtype == np.uint8
    assert np.abs(back["data/img"].astype(int) - arrays["data/img"]).mean() < 10  # lossy codec, close
