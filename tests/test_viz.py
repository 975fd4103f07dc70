"""Rerun views of dataset episodes (read back from the saved .rrd), lerobot-dataset-viz on our
datasets offline, the benchmark plots and the progress-bar rule."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tamma_lerobot.viz.rrd import summarize_rrd

BIN = Path(sys.executable).parent
H, W, N_FRAMES = 48, 64, 10
INTR = {"fx": 50.0, "fy": 50.0, "cx": 31.5, "cy": 23.5, "width": W, "height": H}
STATE = ([f"panda_joint{i}.pos" for i in range(1, 8)] + ["gripper.pos", "base_x.pos", "base_y.pos", "base_yaw.pos"]
         + [f"wrist_cam_{a}.pos" for a in ("x", "y", "z", "qw", "qx", "qy", "qz")])
ACTION = [f"panda_joint{i}.pos" for i in range(1, 8)] + ["gripper.pos", "base_goal_x.pos", "base_goal_y.pos",
                                                          "base_goal_yaw.pos"]


def camera_height(ep: int, t: int) -> float:
    return 0.8 + 0.02 * t + 0.1 * ep


@pytest.fixture(scope="module")
def scan_dataset(tmp_path_factory):
    """A mobile-Panda-like scan: the wrist camera looks straight down at the floor (z = 0) from a
    known, rising height; depth is LeRobot's depth video; two views of episode 0 are marked."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path_factory.mktemp("scan") / "scan"
    feats = {
        "observation.state": {"dtype": "float32", "shape": (len(STATE),), "names": STATE},
        "action": {"dtype": "float32", "shape": (len(ACTION),), "names": ACTION},
        "observation.images.wrist_depth": {"dtype": "video", "shape": (H, W, 1),
                                           "names": ["height", "width", "channels"], "info": {"is_depth_map": True}},
    }
    ds = LeRobotDataset.create("local/scan", fps=10, features=feats, root=root, robot_type="tamma_mobile_panda",
                               use_videos=True)
    for ep in range(2):
        for t in range(N_FRAMES):
            z = camera_height(ep, t)
            # optical axis down: R = diag(1, -1, -1), quaternion (w, x, y, z) = (0, 1, 0, 0)
            state = np.zeros(len(STATE), np.float32)
            state[8:10] = [0.1 * t, 0.05 * t]
            state[11:18] = [0.1 * t, 0.05 * t, z, 0.0, 1.0, 0.0, 0.0]
            action = np.zeros(len(ACTION), np.float32)
            action[8:10] = [0.1 * t + 0.1, 0.05 * t]
            depth = np.full((H, W, 1), round(z * 1000), np.uint16)
            ds.add_frame({"observation.state": state, "action": action, "observation.images.wrist_depth": depth,
                          "task": "scan"})
        ds.save_episode()
    ds.finalize()
    (root / "meta" / "cameras.json").write_text(json.dumps({"wrist": {
        "type": "tamma_sim_rgbd", "intrinsics": INTR, "depth_unit": "mm", "T_base_cam": None,
        "pose_features": STATE[11:18], "mount": "panda_hand", "T_hand_cam": np.eye(4).tolist()}}))
    views = [{"episode_index": 0, "subscene": "floor", "view": k, "frame_index": f, "rig": "default"}
             for k, f in enumerate((3, 7))] + [{"episode_index": 1, "subscene": "floor", "view": 0, "frame_index": 2}]
    (root / "meta" / "tamma_scan_views.jsonl").write_text("".join(json.dumps(v) + "\n" for v in views))
    return root


def _positions(path: Path, entity: str) -> list[np.ndarray]:
    from rerun.experimental import RrdReader

    out = []
    for chunk in RrdReader(str(path)).store().stream().to_chunks():
        if str(chunk.entity_path) == entity:
            for row in chunk.to_record_batch().column("Points3D:positions").to_pylist():
                if row is not None:
                    out.append(np.asarray(row, dtype=np.float64))
    return out


def test_scan_episode_view(scan_dataset, tmp_path):
    from tamma_lerobot.viz.episode import record_episode_rrd

    out = record_episode_rrd(scan_dataset, 0, tmp_path / "scan.rrd", progress=False, max_points=500)
    s = summarize_rrd(out)
    assert s["/world/pointcloud"]["frames"] == list(range(N_FRAMES))  # unprojected depth, every frame
    cam = s["/world/cameras/wrist"]
    assert cam["frames"] == list(range(N_FRAMES)) and any("Pinhole" in c for c in cam["components"])
    for k in (0, 1):  # the two views of episode 0, not the one of episode 1
        assert s[f"/world/scan_views/view_{k:02d}"]["static"]
        assert any("Pinhole" in c for c in s[f"/world/scan_views/view_{k:02d}"]["components"])
        pts = _positions(out, f"/world/scan_points/view_{k:02d}")[0]
        assert len(pts) == 500 and np.median(np.abs(pts[:, 2])) < 0.02  # the floor, in the map frame
        # under the camera of that view, which is at (0.1 t, 0.05 t): the footprint's centre
        t = (3, 7)[k]
        centre = (pts[:, :2].min(0) + pts[:, :2].max(0)) / 2
        assert np.abs(centre - [0.1 * t, 0.05 * t]).max() < 0.03, centre
    assert "/world/scan_views/view_02" not in s
    assert s["/world/base"]["frames"] == list(range(N_FRAMES)) and s["/world/base/path"]["static"]
    assert s["/world/action/target"]["frames"] == list(range(N_FRAMES))
    assert s["/action"]["rows"] == N_FRAMES and s["/state"]["rows"] == N_FRAMES
    clouds = _positions(out, "/world/pointcloud")
    assert len(clouds) == N_FRAMES and all(np.median(np.abs(c[:, 2])) < 0.02 for c in clouds)


def test_scan_card(scan_dataset):
    import yaml

    from tamma_lerobot.datasets.card import build_dataset_card

    text = str(build_dataset_card(scan_dataset))
    meta = yaml.safe_load(text.split("\n---\n", 1)[0].removeprefix("---\n"))["tamma_lerobot"]
    wrist = meta["cameras"]["wrist"]
    assert "wrist_cam_x.pos" in wrist["extrinsics"]["T_map_cam"] and wrist["intrinsics"] == INTR
    assert meta["robot_type"] == "tamma_mobile_panda" and meta["sim"] is True and meta["total_episodes"] == 2
    units = meta["features"]["observation.state"]["unit"]
    assert "base_x.pos .. base_y.pos (m)" in units and "wrist_cam_qw.pos .. wrist_cam_qz.pos (unit quaternion)" in units
    assert "Scan views: 3 posed frames in 2 episode(s), subscenes floor" in text


def test_lerobot_dataset_viz_python_entry_on_depth_dataset(scan_dataset, tmp_path):
    """LeRobot's own viewer takes our scan dataset (depth video, 18-D state) offline."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.scripts.lerobot_dataset_viz import visualize_dataset

    ds = LeRobotDataset("local/scan", root=scan_dataset, episodes=[1])
    import rerun as rr

    out = visualize_dataset(ds, episode_index=1, num_workers=0, save=True, output_dir=tmp_path, mode="local")
    rr.disconnect()  # flush and close LeRobot's global recording
    s = summarize_rrd(out)
    assert s["/observation.images.wrist_depth"]["rows"] == N_FRAMES and s["/state"]["rows"] == N_FRAMES


@pytest.fixture(scope="module")
def metaworld_dataset(tmp_path_factory):
    from tamma_lerobot.datasets.record_metaworld import record_metaworld

    root = tmp_path_factory.mktemp("mw") / "mw"
    record_metaworld("reach-v3", n_episodes=1, root=root, video=True, render_size=96, n_points=128, progress=False)
    return root


def test_metaworld_episode_view_cli(metaworld_dataset, tmp_path, capsys):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from tamma_lerobot.viz.episode import main

    n = LeRobotDataset("local/mw", root=metaworld_dataset).meta.total_frames
    out = tmp_path / "mw.rrd"
    assert main([str(metaworld_dataset), "--episode", "0", "--save", str(out), "--images"]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    s = summarize_rrd(out)
    for entity in ("/world/pointcloud", "/world/ee/tcp", "/world/action/target", "/images/corner2"):
        assert s[entity]["frames"] == list(range(n)), entity
    for entity in ("/world/ee/path", "/world/action/trajectory", "/world/cameras/corner2", "/info"):
        assert s[entity]["static"], entity
    assert all(len(c) == 128 for c in _positions(out, "/world/pointcloud"))
    # the measured tcp path starts where the integrated actions start
    tcp = _positions(out, "/world/ee/tcp")
    assert np.allclose(tcp[0][0], _first_strip(out, "/world/action/trajectory")[0], atol=1e-6)
    assert main([str(metaworld_dataset), "--episode", "5", "--save", str(tmp_path / "x.rrd")]) == 2


def _first_strip(path: Path, entity: str) -> np.ndarray:
    from rerun.experimental import RrdReader

    for chunk in RrdReader(str(path)).store().stream().to_chunks():
        if str(chunk.entity_path) == entity:
            return np.asarray(chunk.to_record_batch().column("LineStrips3D:strips").to_pylist()[0][0])
    raise AssertionError(entity)


def test_lerobot_dataset_viz_cli_on_metaworld(metaworld_dataset, tmp_path):
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run([str(BIN / "lerobot-dataset-viz"), "--repo-id", "local/mw", "--root", str(metaworld_dataset),
                           "--episode-index", "0", "--save", "1", "--output-dir", str(tmp_path), "--num-workers", "0"],
                          env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (out,) = tmp_path.glob("*.rrd")
    s = summarize_rrd(out)
    assert s["/observation.images.corner2"]["rows"] == s["/action"]["rows"] > 0


def test_zarr_import_view_uses_cloud_colours(tmp_path):
    from test_dp3_zarr import LENGTHS, make_arrays, write_store

    from tamma_lerobot.datasets.dp3_zarr import import_dp3_zarr
    from tamma_lerobot.viz.episode import record_episode_rrd

    arrays = make_arrays(channels=6, img=True)
    arrays["data/point_cloud"][..., 3:] = np.abs(arrays["data/point_cloud"][..., 3:]) % 1.0
    root = import_dp3_zarr(write_store(tmp_path / "s.zarr", arrays), "local/z", tmp_path / "ds")
    out = record_episode_rrd(root, 1, tmp_path / "z.rrd", progress=False, images=True)
    s = summarize_rrd(out)
    assert s["/world/pointcloud"]["frames"] == list(range(LENGTHS[1]))
    assert s["/images/cam"]["rows"] == LENGTHS[1]  # no camera model: the image is shown in 2-D
    from rerun.experimental import RrdReader

    for chunk in RrdReader(str(out)).store().stream().to_chunks():
        if str(chunk.entity_path) == "/world/pointcloud":
            colors = np.asarray(chunk.to_record_batch().column("Points3D:colors").to_pylist()[0], dtype=np.uint32)
            break
    first = arrays["data/point_cloud"][LENGTHS[0], :, 3:]  # episode 1's first frame
    rgba = np.stack([(colors >> s_) & 255 for s_ in (24, 16, 8)], 1)
    assert np.abs(rgba - np.clip(first * 255, 0, 255).astype(np.uint8)).max() <= 1


def test_training_log_parsing_and_plots(tmp_path):
    from matplotlib.image import imread

    from tamma_lerobot.viz.plots import parse_train_log, plot_success_bars, plot_training_curve

    log = tmp_path / "train.log"
    lines = ["INFO cfg {'log_freq': 50, 'steps': 1100}"]
    for k in range(1, 23):
        step = 50 * k
        label = str(step) if step < 1000 else "1K"
        lines.append(f"Training: ...INFO 2026 ot_train.py:641 step:{label} smpl:6K ep:68 epch:6.76 "
                     f"loss:{1.0 / k:.3f} grdn:6.970 lr:5.1e-06")
    log.write_text("\n".join(lines))
    steps, losses = parse_train_log(log)
    assert steps == [50 * k for k in range(1, 23)] and losses[0] == 1.0 and losses[-1] == pytest.approx(0.045)
    png = plot_training_curve({"dp3": log, "other": [(50, 0.5), (100, 0.2)]}, tmp_path / "img" / "curve.png",
                              title="t")
    assert imread(png).shape[2] in (3, 4)
    bars = plot_success_bars([{"label": "a", "clean": 55.0, "noisy": None}, {"label": "b", "clean": 100.0,
                                                                          "noisy": 20.0}],
                             tmp_path / "img" / "bars.png", value_keys=("clean", "noisy"))
    assert bars.stat().st_size > 1000


def test_benchmark_plots_from_results(tmp_path):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from plots import arx5_desk_plots, latest_arx5_rows, metaworld_plots

    (tmp_path / "bowl").mkdir()
    (tmp_path / "bowl" / "train.log").write_text("'batch_size': 64\ncfg.steps=100 (100)\nstep:50 loss:0.3\n"
                                                 "step:100 loss:0.1\n")
    rows = [{"task": "bowl", "demos": 20, "clean": {"pc_success": 55.0, "n_episodes": 20}, "noisy": None},
            {"task": "bowl", "demos": 20, "clean": {"pc_success": 60.0, "n_episodes": 20},
             "noisy": {"pc_success": 10.0}}]
    latest = latest_arx5_rows(rows)
    assert latest == [rows[1]]
    written = arx5_desk_plots(latest, tmp_path, img_dir=tmp_path / "img")
    assert [p.name for p in written] == ["bench_arx5_desk_success.png", "bench_arx5_desk_training.png"]
    mw = [{"task": "reach-v3", "policy": "dp3", "steps": 10, "batch_size": 2, "pc_success": 10.0, "n_episodes": 20}]
    written = metaworld_plots(mw, [tmp_path], img_dir=tmp_path / "img")
    assert [p.name for p in written] == ["bench_metaworld_success.png"]  # no train log for reach-v3 here


def test_progress_bars_only_where_someone_watches(monkeypatch):
    from tamma_lerobot.progress import progress_bar, progress_enabled

    class Tty(io.StringIO):
        def isatty(self):
            return True

    for var in ("TAMMA_PROGRESS", "SLURM_JOB_ID", "SLURM_PTY_PORT"):
        monkeypatch.delenv(var, raising=False)
    assert progress_enabled(Tty()) and not progress_enabled(io.StringIO())
    monkeypatch.setenv("SLURM_JOB_ID", "1")
    assert not progress_enabled(Tty())  # a batch job's log
    monkeypatch.setenv("SLURM_PTY_PORT", "4242")
    assert progress_enabled(Tty())  # srun --pty
    monkeypatch.setenv("TAMMA_PROGRESS", "0")
    assert not progress_enabled(Tty())
    monkeypatch.setenv("TAMMA_PROGRESS", "1")
    assert progress_enabled(io.StringIO())
    out = Tty()
    bar = progress_bar(range(3), total=3, desc="x", file=out)
    assert list(bar) == [0, 1, 2]
    bar.close()
    assert "3/3" in out.getvalue() and "<00:00" in out.getvalue()  # elapsed<remaining: the ETA
