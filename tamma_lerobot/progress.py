"""Progress bars with an ETA for our long commands (tqdm), off where nobody watches them.

A bar is shown when stderr is a terminal and the process is not a Slurm batch job
(``SLURM_JOB_ID`` set without ``SLURM_PTY_PORT``, i.e. not ``srun --pty``); ``TAMMA_PROGRESS=1``
forces bars on (e.g. a log that should keep them) and ``TAMMA_PROGRESS=0`` off. tqdm's bar shows
elapsed and remaining time (``[01:23<04:56]``) and the rate.
"""

from __future__ import annotations

import os
import sys

from tqdm import tqdm


def progress_enabled(stream=None) -> bool:
    forced = os.environ.get("TAMMA_PROGRESS")
    if forced in ("0", "1"):
        return forced == "1"
    if os.environ.get("SLURM_JOB_ID") and not os.environ.get("SLURM_PTY_PORT"):
        return False
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def progress_bar(iterable=None, *, total=None, desc: str | None = None, unit: str = "it",
                 enabled: bool | None = None, file=None, **kwargs) -> tqdm:
    """``tqdm`` with our on/off rule; ``enabled`` True/False overrides it (None: decide)."""
    file = sys.stderr if file is None else file
    show = progress_enabled(file) if enabled is None else bool(enabled)
    return tqdm(iterable, total=total, desc=desc, unit=unit, disable=not show, file=file, dynamic_ncols=True,
                **kwargs)
