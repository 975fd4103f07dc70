"""Experiments as hydra configs (tamma_lerobot.experiments, configs/): every config option composes
into LeRobot's own config classes; a hydra run trains exactly what lerobot-train trains with the
same values and evaluates exactly what lerobot-eval evaluates; a 2x1 multirun writes one directory
per run and a summary table; the submitit launcher runs a sweep through submitit's local executor;
the Slurm launcher config renders a valid sbatch script. Tiny synthetic point-cloud dataset, a few
steps of Simple DP3 on CPU."""

from __future__ import annotations

import csv
import inspect
import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from helpers import make_tiny_pointcloud_dataset

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
EXP = [sys.executable, "-m", "tamma_lerobot.experiments"]
N_POINTS = 64  # the tiny dataset's clouds; the MetaWorld env samples the same number for evaluation
CKPT = Path("train/checkpoints/last/pretrained_model")


def run(args, cwd, check=True, env=None):
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), **(env or {})}
    proc = subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=900)
    if check:
        assert proc.returncode == 0, f"{args[:3]} failed:\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}"
    return proc


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("data") / "tiny_pc"
    make_tiny_pointcloud_dataset(root, n_points=N_POINTS)
    return root


def common_overrides(dataset):
    """The values shared by the hydra runs below and their plain-LeRobot twins."""
    return [
        "env=metaworld_pc", f"env.n_points={N_POINTS}", "env.episode_length=8",
        "eval.n_episodes=1", "eval.batch_size=1",
        "dataset.repo_id=local/tiny_pc", f"dataset.root={dataset}",
        "policy.device=cpu", "steps=2", "batch_size=8", "num_workers=0", "log_freq=1",
    ]


# ---- composition (no training) -------------------------------------------------------------------

def compose(name, overrides=(), hydra=False):
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    from tamma_lerobot.experiments.config_tree import config_dir

    with initialize_config_dir(str(config_dir()), version_base="1.3"):
        return hydra_compose(name, overrides=list(overrides), return_hydra_config=hydra)


def plain(cfg):
    from omegaconf import OmegaConf

    d = OmegaConf.to_container(cfg, resolve=True, throw_on_missing=True)
    d.pop("experiment", None)
    return d


@pytest.mark.parametrize("policy", ["dp3_simple", "dp3_full"])
@pytest.mark.parametrize("env", ["null", "metaworld_pc", "arx5_desk"])
@pytest.mark.parametrize("data", ["metaworld_door_open", "arx5_desk_drawer"])
def test_train_configs_decode_into_lerobot(policy, env, data):
    from lerobot.configs.train import TrainPipelineConfig

    from tamma_lerobot.experiments import bridge

    env_override = [] if env == "null" else [f"env={env}"]
    d = plain(compose("train", [f"policy={policy}", *env_override, f"dataset={data}", "output_dir=/tmp/unused"]))
    cfg = bridge.decode(TrainPipelineConfig, d, "lerobot-train")
    assert cfg.policy.type == "dp3" and cfg.policy.preset == policy.removeprefix("dp3_")
    assert cfg.dataset.repo_id == d["dataset"]["repo_id"]
    assert (cfg.env is None) == (env == "null")
    if cfg.env is not None:
        assert cfg.env.type == {"metaworld_pc": "metaworld_pc", "arx5_desk": "tamma_arx5_desk"}[env]


def test_policy_presets_change_nothing_but_the_preset():
    """The swept keys listed in configs/policy/*.yaml resolve to DP3Config's own defaults: composing
    dp3_simple gives exactly DP3Config(preset="simple", push_to_hub=False)."""
    import dataclasses

    from lerobot.configs.train import TrainPipelineConfig

    from tamma_lerobot.experiments import bridge
    from tamma_lerobot.policies.dp3.configuration_dp3 import DP3Config

    d = plain(compose("train", ["output_dir=/tmp/unused", "policy.device=cpu"]))
    got = bridge.decode(TrainPipelineConfig, d, "lerobot-train").policy
    want = DP3Config(preset="simple", push_to_hub=False, device="cpu")
    assert {f.name: getattr(got, f.name) for f in dataclasses.fields(got)} == {
        f.name: getattr(want, f.name) for f in dataclasses.fields(want)
    }
    # and an override reaches the dataclass
    d = plain(compose("train", ["output_dir=/tmp/unused", "policy.num_inference_steps=4"]))
    assert bridge.decode(TrainPipelineConfig, d, "lerobot-train").policy.num_inference_steps == 4


def test_eval_record_and_recorder_configs_decode():
    from lerobot.configs.eval import EvalPipelineConfig
    from lerobot.scripts.lerobot_record import RecordConfig

    from tamma_lerobot.datasets.record_metaworld import record_metaworld
    from tamma_lerobot.experiments import bridge

    for env in ("metaworld_pc", "arx5_desk"):
        d = plain(compose("eval", [f"env={env}", "policy.path=/ckpt", "output_dir=/tmp/unused"]))
        assert d["policy"] == {"path": "/ckpt", "device": None, "num_inference_steps": None, "n_action_steps": None,
                               "inference_dtype": None, "inference_backend": None}
        cfg = bridge.decode(EvalPipelineConfig, {k: v for k, v in d.items() if k != "policy"}, "lerobot-eval")
        assert cfg.env.task and cfg.eval.use_async_envs is False

    for robot, teleop in [("arx5_follower_sim", "arx5_leader_sim"), ("mobile_panda_sim", "scanner"),
                          ("arx5_follower_real", "arx5_leader_real")]:
        extra = ["robot.cameras.d435.serial_number_or_name=123"] if robot.endswith("real") else []
        d = plain(compose("record", [f"robot={robot}", f"teleop={teleop}", *extra]))
        cfg = bridge.decode(RecordConfig, d, "lerobot-record")
        assert cfg.dataset.push_to_hub is False and cfg.teleop is not None
    # a hardware config without its camera serial does not compose into a run
    with pytest.raises(Exception, match="serial_number_or_name"):
        plain(compose("record", ["robot=arx5_follower_real"]))

    # record-metaworld's keys are exactly the recorder's keyword arguments
    inspect.signature(record_metaworld).bind(**plain(compose("record_metaworld")))


def test_slurm_launcher_renders_a_valid_sbatch_script(tmp_path, monkeypatch):
    """hydra/launcher=slurm through submitit's own parameter validation and sbatch template (the
    mapping is the launcher plugin's, SlurmLauncher.launch). Nothing is submitted: submitit only
    checks that an `srun` exists, so a dummy one is put on PATH."""
    import submitit
    from hydra.core.hydra_config import HydraConfig
    from hydra_plugins.hydra_submitit_launcher.config import BaseQueueConf
    from omegaconf import OmegaConf

    cfg = compose("train", ["hydra/launcher=slurm", "hydra.launcher.partition=gpu",
                            f"hydra.sweep.dir={tmp_path}/sweep"], hydra=True)
    HydraConfig.instance().set_config(cfg)
    launcher = OmegaConf.to_container(cfg.hydra.launcher, resolve=True)
    assert launcher["_target_"].endswith("SlurmLauncher")
    assert launcher["submitit_folder"] == f"{tmp_path}/sweep/.submitit/%j"

    (tmp_path / "bin").mkdir()
    (tmp_path / "bin" / "srun").write_text("#!/bin/sh\nexit 1\n")
    (tmp_path / "bin" / "srun").chmod(0o755)
    monkeypatch.setenv("PATH", f"{tmp_path / 'bin'}:{os.environ['PATH']}")
    executor = submitit.AutoExecutor(cluster="slurm", folder=launcher["submitit_folder"],
                                     slurm_max_num_timeout=launcher["max_num_timeout"])
    base = set(OmegaConf.structured(BaseQueueConf).keys())
    params = {k if k in base else f"slurm_{k}": v for k, v in launcher.items()
              if k not in {"submitit_folder", "max_num_timeout", "_target_"}}
    executor.update_parameters(**params)  # raises on a parameter submitit does not know
    script = executor._executor._make_submission_file_text("python -u -m submitit.core._submit X", "uid")
    for line in ["#SBATCH --partition=gpu", "#SBATCH --gpus-per-node=1", "#SBATCH --cpus-per-task=8",
                 "#SBATCH --mem=64GB", "#SBATCH --time=720", "#SBATCH --ntasks-per-node=1",
                 "#SBATCH --job-name=train", "export HF_HUB_OFFLINE=1", "export MUJOCO_GL=egl"]:
        assert line in script, f"{line!r} not in the sbatch script:\n{script}"

    local = compose("train", ["hydra/launcher=local"], hydra=True).hydra.launcher
    assert local._target_.endswith("LocalLauncher") and local.gpus_per_node == 0


def test_tamma_exp_console_script_is_declared():
    scripts = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
    module, func = scripts["tamma-exp"].split(":")
    assert callable(getattr(__import__(module, fromlist=[func]), func))


def test_summary_table_from_run_dirs(tmp_path):
    """Rows from run.json + metrics.jsonl + eval/eval_info.json; the swept keys label the rows; runs
    that differ only in seed are pooled; failed runs are listed."""
    from tamma_lerobot.experiments.summary import write_summary

    def fake_run(i, overrides, losses, success, status="done"):
        d = tmp_path / str(i)
        (d / "eval").mkdir(parents=True)
        (d / "run.json").write_text(json.dumps({"overrides": overrides, "status": status, "wall_s": 10.0,
                                                "eval_dir": "eval", "metrics": "metrics.jsonl"}))
        lines = [{"num_processes": 1}] + [{"step": s + 1, "loss": v, "t_s": 1.0 + 0.5 * s} for s, v in enumerate(losses)]
        (d / "metrics.jsonl").write_text("\n".join(json.dumps(x) for x in lines))
        if success is not None:
            (d / "eval" / "eval_info.json").write_text(json.dumps(
                {"overall": {"pc_success": success, "avg_sum_reward": success / 10, "avg_max_reward": 1.0,
                             "n_episodes": 10}}))

    fake_run(0, ["steps=5", "policy.num_inference_steps=1", "seed=0"], [1.0, 0.5], 40.0)
    fake_run(1, ["steps=5", "policy.num_inference_steps=1", "seed=1"], [1.0, 0.7], 60.0)
    fake_run(2, ["steps=5", "policy.num_inference_steps=4", "seed=0"], [1.0, 0.2], 90.0)
    fake_run(3, ["steps=5", "policy.num_inference_steps=4", "seed=1"], [1.0], None, status="failed")
    md, csv_path = write_summary(tmp_path)
    text = md.read_text()
    assert "Common overrides: `steps=5`" in text
    assert "| 0 | policy.num_inference_steps=1 seed=0 | done | 40.0 | 4.000 | 1.000 | 10 | 2 | 2.00 | 0.7500 |" in text
    assert "run 3: failed" in text
    assert "| policy.num_inference_steps=1 | 2 | 50.0 ± 10.0 | 5.000 ± 1.000 | 0.8000 ± 0.0500 | 2.00 ± 0.00 |" in text
    rows = list(csv.DictReader(open(csv_path)))
    assert [r["run"] for r in rows] == ["0", "1", "2", "3"]
    assert float(rows[2]["pc_success"]) == 90.0 and float(rows[2]["final_loss"]) == pytest.approx(0.6)
    assert rows[3]["pc_success"] == "" and rows[3]["status"] == "failed"


# ---- real runs -----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def sweep(dataset, tmp_path_factory):
    """A 2x1 multirun with the default (in-process, sequential) launcher: train + evaluate each run."""
    work = tmp_path_factory.mktemp("sweep")
    proc = run([*EXP, "train", "-m", *common_overrides(dataset), "policy.num_inference_steps=1,4", "seed=0",
                f"hydra.sweep.dir={work / 'sweep'}"], work)
    return work / "sweep", proc


def test_sweep_writes_one_directory_per_run_and_a_summary(sweep):
    sweep_dir, proc = sweep
    runs = [sweep_dir / "0", sweep_dir / "1"]
    losses = []
    for run_dir, steps in zip(runs, (1, 4), strict=True):
        record = json.loads((run_dir / "run.json").read_text())
        assert record["status"] == "done" and f"policy.num_inference_steps={steps}" in record["overrides"]
        train_cfg = json.loads((run_dir / CKPT / "train_config.json").read_text())
        assert train_cfg["policy"]["num_inference_steps"] == steps and train_cfg["seed"] == 0
        assert (run_dir / "eval" / "eval_info.json").is_file()
        metrics = [json.loads(s) for s in (run_dir / "metrics.jsonl").read_text().splitlines()][1:]
        assert [m["step"] for m in metrics] == [1, 2]
        losses.append([m["loss"] for m in metrics])
    # num_inference_steps acts at inference only, so both runs trained identically: the second job
    # of the in-process launcher saw no state (RNG, argv, LeRobot's parser globals) of the first
    assert losses[0] == losses[1]

    rows = list(csv.DictReader(open(sweep_dir / "summary.csv")))
    assert [r["overrides"] for r in rows] == ["policy.num_inference_steps=1", "policy.num_inference_steps=4"]
    for row, run_dir, run_losses in zip(rows, runs, losses, strict=True):
        overall = json.loads((run_dir / "eval" / "eval_info.json").read_text())["overall"]
        assert float(row["pc_success"]) == overall["pc_success"]
        assert float(row["avg_sum_reward"]) == overall["avg_sum_reward"]
        assert int(row["n_episodes"]) == overall["n_episodes"] == 1
        assert float(row["final_loss"]) == pytest.approx(sum(run_losses) / 2)
        assert float(row["steps_per_s"]) > 0 and int(row["steps"]) == 2
    text = (sweep_dir / "summary.md").read_text()
    assert "| run | overrides | status | success % |" in text and text.count("| done |") == 2
    assert "# Sweep summary (2 runs)" in proc.stdout  # printed when the multirun ends


def test_hydra_run_trains_the_same_checkpoint_as_lerobot_train(sweep, dataset, tmp_path):
    """Run 0 of the sweep against lerobot-train given the same values on its own command line."""
    ours = sweep[0] / "0"
    run([BIN / "lerobot-train", "--policy.type=dp3", "--policy.preset=simple", "--policy.push_to_hub=false",
         "--policy.device=cpu", "--policy.num_inference_steps=1", "--dataset.repo_id=local/tiny_pc",
         f"--dataset.root={dataset}", "--env.type=metaworld_pc", f"--env.n_points={N_POINTS}",
         "--env.episode_length=8", "--eval.n_episodes=1", "--eval.batch_size=1", "--eval.use_async_envs=false",
         "--steps=2", "--batch_size=8", "--num_workers=0", "--log_freq=1", "--seed=0", "--env_eval_freq=0",
         "--wandb.enable=false", f"--output_dir={tmp_path / 'train'}"], tmp_path)
    theirs = tmp_path

    a = json.loads((ours / CKPT / "train_config.json").read_text())
    b = json.loads((theirs / CKPT / "train_config.json").read_text())
    assert a.pop("output_dir") != b.pop("output_dir")
    assert a == b
    policy_a, policy_b = (json.loads((d / CKPT / "config.json").read_text()) for d in (ours, theirs))
    assert policy_a == policy_b
    wa, wb = load_file(ours / CKPT / "model.safetensors"), load_file(theirs / CKPT / "model.safetensors")
    assert wa.keys() == wb.keys()
    for k in wa:
        assert torch.equal(wa[k], wb[k]), k


def test_eval_config_overrides_the_checkpoint_like_lerobot_eval_flags(sweep):
    """policy.path + policy.<key> in a composed eval config reach LeRobot the way
    `lerobot-eval --policy.path=... --policy.<key>=...` do, and leave no state behind."""
    from lerobot.configs import parser
    from lerobot.configs.eval import EvalPipelineConfig

    from tamma_lerobot.experiments import bridge

    ckpt = sweep[0] / "0" / CKPT
    d = plain(compose("eval", [f"policy.path={ckpt}", "policy.num_inference_steps=4", "output_dir=/tmp/unused"]))
    cfg = bridge.decode(EvalPipelineConfig, d, "lerobot-eval")
    assert cfg.policy.num_inference_steps == 4  # the checkpoint says 1
    assert cfg.policy.n_action_steps == 8 and str(cfg.policy.pretrained_path) == str(ckpt)
    assert parser._config_path_args == {} and parser._config_yaml_overrides == {}
    assert sys.argv[0] != "lerobot-eval"


@pytest.mark.slow
def test_tamma_exp_eval_matches_lerobot_eval(sweep, tmp_path):
    ckpt = sweep[0] / "0" / CKPT
    same = {"n_points": N_POINTS, "episode_length": 8, "n_episodes": 1, "batch_size": 1}
    run([*EXP, "eval", f"policy.path={ckpt}", "policy.device=cpu", "policy.num_inference_steps=4",
         f"env.n_points={same['n_points']}", f"env.episode_length={same['episode_length']}",
         f"eval.n_episodes={same['n_episodes']}", f"eval.batch_size={same['batch_size']}",
         f"hydra.run.dir={tmp_path / 'ours'}"], tmp_path)
    run([BIN / "lerobot-eval", f"--policy.path={ckpt}", "--policy.device=cpu", "--policy.num_inference_steps=4",
         "--env.type=metaworld_pc", "--env.task=door-open-v3", f"--env.n_points={same['n_points']}",
         f"--env.episode_length={same['episode_length']}", f"--eval.n_episodes={same['n_episodes']}",
         f"--eval.batch_size={same['batch_size']}", "--eval.use_async_envs=false", "--seed=1000",
         f"--output_dir={tmp_path / 'theirs'}"], tmp_path)
    a = json.loads((tmp_path / "ours" / "eval" / "eval_info.json").read_text())["overall"]
    b = json.loads((tmp_path / "theirs" / "eval_info.json").read_text())["overall"]
    for key in ("pc_success", "avg_sum_reward", "avg_max_reward", "n_episodes"):
        assert a[key] == b[key], key


@pytest.mark.slow  # the slurm extra's local executor: 20 s of the 2-core CI budget
def test_submitit_local_launcher_runs_a_sweep(dataset, tmp_path):
    """hydra/launcher=local: each run is pickled into its own process by submitit's local executor."""
    sweep_dir = tmp_path / "sweep"
    proc = run([*EXP, "train", "-m", "hydra/launcher=local", "dataset.repo_id=local/tiny_pc",
                f"dataset.root={dataset}", "policy.device=cpu", "steps=1", "batch_size=8", "num_workers=0",
                "seed=0,1", f"hydra.sweep.dir={sweep_dir}"], tmp_path,
               env={"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"})  # two jobs at once: torch threads would thrash 2 cores
    jobs = sorted((sweep_dir / ".submitit").glob("*_result.pkl"))
    assert len(jobs) == 2, proc.stdout[-2000:]
    for i in (0, 1):
        record = json.loads((sweep_dir / str(i) / "run.json").read_text())
        assert record["status"] == "done" and f"seed={i}" in record["overrides"]
        assert (sweep_dir / str(i) / CKPT / "model.safetensors").is_file()
    # each job logged to its own submitit files, not to the launching process
    outs = (sweep_dir / ".submitit").glob("*_log.out")
    logs = [p.read_text() + p.with_suffix(".err").read_text() for p in outs]
    assert len(logs) == 2 and all("End of training" in s for s in logs)
    text = (sweep_dir / "summary.md").read_text()
    assert "| 0 | seed=0 | done |" in text and "| 1 | seed=1 | done |" in text
    assert "## Pooled over seeds" in text


def test_a_failed_run_fails_the_command_and_is_recorded(tmp_path):
    proc = run([*EXP, "train", "dataset.repo_id=local/none", f"dataset.root={tmp_path / 'missing'}",
                "policy.preset=huge", f"hydra.run.dir={tmp_path / 'run'}"], tmp_path, check=False)
    assert proc.returncode != 0
    record = json.loads((tmp_path / "run" / "run.json").read_text())
    assert record["status"] == "failed" and "huge" in record["error"]
