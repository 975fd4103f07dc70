"""``tamma-exp``: hydra front end over LeRobot's training, evaluation and recording.

    tamma-exp train [overrides]          configs/train.yaml  -> lerobot-train (+ lerobot-eval with an env)
    tamma-exp eval policy.path=CKPT ...  configs/eval.yaml   -> lerobot-eval
    tamma-exp record [overrides]         configs/record.yaml -> lerobot-record (robot + teleoperator)
    tamma-exp record-metaworld [...]     configs/record_metaworld.yaml -> MetaWorld expert demos
    tamma-exp summarize SWEEP_DIR        (re)write summary.md / summary.csv of a sweep

Everything after the subcommand is hydra's command line: ``-m`` sweeps, ``--cfg job`` prints the
composed config, ``--help`` lists the config groups, ``hydra/launcher=slurm`` submits to Slurm.
Same as ``python -m tamma_lerobot.experiments ...``.
"""

from __future__ import annotations

import sys

from tamma_lerobot.experiments import tasks
from tamma_lerobot.experiments.config_tree import config_dir

# subcommand -> (task function, primary config name)
SUBCOMMANDS = {
    "train": (tasks.train_task, "train"),
    "eval": (tasks.eval_task, "eval"),
    "record": (tasks.record_task, "record"),
    "record-metaworld": (tasks.record_metaworld_task, "record_metaworld"),
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(__doc__)
        return 0 if argv else 2
    command, rest = argv[0], argv[1:]
    if command == "summarize":
        from tamma_lerobot.experiments.summary import main as summarize

        return summarize(rest)
    if command not in SUBCOMMANDS:
        print(f"tamma-exp: unknown command {command!r}; use one of {', '.join([*SUBCOMMANDS, 'summarize'])}",
              file=sys.stderr)
        return 2
    import hydra

    task, config_name = SUBCOMMANDS[command]
    saved = sys.argv
    sys.argv = [f"tamma-exp {command}", *rest]  # hydra parses sys.argv
    try:
        hydra.main(version_base="1.3", config_path=str(config_dir()), config_name=config_name)(task)()
    finally:
        sys.argv = saved
    return 0


if __name__ == "__main__":
    sys.exit(main())
