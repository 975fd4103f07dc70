"""Experiments as hydra configs over LeRobot's own training, evaluation and recording.

- :mod:`~tamma_lerobot.experiments.cli`: the ``tamma-exp`` entry point (subcommands -> hydra apps)
- :mod:`~tamma_lerobot.experiments.tasks`: the hydra task functions (one job = one run directory)
- :mod:`~tamma_lerobot.experiments.bridge`: composed dict -> draccus -> LeRobot's ``train``,
  ``eval_main``, ``record``
- :mod:`~tamma_lerobot.experiments.metrics`: per-step loss and time of a LeRobot training run
- :mod:`~tamma_lerobot.experiments.summary`: a sweep's summary table (markdown + CSV)
- :mod:`~tamma_lerobot.experiments.worker`: one process of a multi-process (accelerate) run

The config tree is the repository's ``configs/`` (see docs/experiments.md).
"""
