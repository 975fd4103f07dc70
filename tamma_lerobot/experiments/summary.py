"""One table for a sweep: per run, its overrides, ``eval_info.json``'s success rate and rewards,
training speed and final loss; then, when runs differ only in ``seed``, the same numbers pooled
over seeds (mean and standard deviation).

Written as ``summary.md`` and ``summary.csv`` in the sweep directory by the hydra callback at the
end of every multirun, or at any time (e.g. while a Slurm sweep is still running, or after a
failed run stopped it) with ``tamma-exp summarize DIR``.

A run directory is recognised by its ``run.json`` (written by ``tamma-exp`` jobs); training numbers
come from its ``metrics.jsonl``, evaluation numbers from its ``eval/eval_info.json``.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback

from tamma_lerobot.experiments.metrics import summarize_metrics

log = logging.getLogger(__name__)

RUN_RECORD = "run.json"
METRICS_FILE = "metrics.jsonl"
EVAL_INFO = "eval_info.json"

# column -> (header, format)
RUN_COLUMNS: dict[str, tuple[str, str]] = {
    "run": ("run", "{}"),
    "overrides": ("overrides", "{}"),
    "status": ("status", "{}"),
    "pc_success": ("success %", "{:.1f}"),
    "avg_sum_reward": ("avg sum reward", "{:.3f}"),
    "avg_max_reward": ("avg max reward", "{:.3f}"),
    "n_episodes": ("episodes", "{}"),
    "steps": ("steps", "{}"),
    "steps_per_s": ("steps/s", "{:.2f}"),
    "final_loss": ("final loss", "{:.4f}"),
    "num_processes": ("procs", "{}"),
    "wall_s": ("wall s", "{:.0f}"),
}
POOLED_METRICS = ["pc_success", "avg_sum_reward", "final_loss", "steps_per_s"]
SEED_KEYS = {"seed"}


def _split_override(o: str) -> tuple[str, str]:
    key, _, value = o.partition("=")
    return key.lstrip("+~"), value


def run_row(run_dir: Path) -> dict[str, Any]:
    record = json.loads((run_dir / RUN_RECORD).read_text())
    row: dict[str, Any] = {
        "run": run_dir.name,
        "run_dir": str(run_dir),
        "overrides_list": list(record.get("overrides", [])),
        "status": record.get("status", "unknown"),
        "wall_s": record.get("wall_s"),
        "error": record.get("error"),
    }
    metrics = run_dir / record.get("metrics", METRICS_FILE)
    if metrics.is_file():
        row.update(summarize_metrics(metrics))
    eval_info = run_dir / record.get("eval_dir", "eval") / EVAL_INFO
    if eval_info.is_file():
        overall = json.loads(eval_info.read_text()).get("overall", {})
        for key in ("pc_success", "avg_sum_reward", "avg_max_reward", "n_episodes"):
            row[key] = overall.get(key)
    return row


def _run_sort_key(p: Path):
    return (0, int(p.name), "") if p.name.isdigit() else (1, 0, p.name)


def collect(sweep_dir: str | Path) -> list[dict[str, Any]]:
    sweep_dir = Path(sweep_dir)
    runs = [p.parent for p in sweep_dir.rglob(RUN_RECORD) if ".submitit" not in p.parts]
    return [run_row(d) for d in sorted(runs, key=_run_sort_key)]


def swept_keys(rows: list[dict]) -> list[str]:
    """Override keys whose value is not the same in every run (the sweep's axes), in first-seen order."""
    values: dict[str, set] = {}
    order: list[str] = []
    for row in rows:
        kv = dict(_split_override(o) for o in row["overrides_list"])
        for k in kv:
            if k not in values:
                values[k] = set()
                order.append(k)
    for row in rows:
        kv = dict(_split_override(o) for o in row["overrides_list"])
        for k in order:
            values[k].add(kv.get(k))
    return [k for k in order if len(values[k]) > 1]


def _label(row: dict, keys: list[str]) -> str:
    kv = dict(_split_override(o) for o in row["overrides_list"])
    return " ".join(f"{k}={kv[k]}" for k in keys if k in kv)


def _fmt(value: Any, fmt: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    try:
        return fmt.format(value)
    except (ValueError, TypeError):
        return str(value)


def _markdown(header: list[str], lines: list[list[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(cell.replace("|", "\\|") for cell in line) + " |" for line in lines]
    return "\n".join(out)


def pooled(rows: list[dict], keys: list[str]) -> list[dict]:
    """Runs grouped by every swept key except the seed; mean and std of each metric per group."""
    group_keys = [k for k in keys if k not in SEED_KEYS]
    groups: dict[str, list[dict]] = {}
    for row in rows:
        groups.setdefault(_label(row, group_keys), []).append(row)
    out = []
    for label, members in groups.items():
        entry: dict[str, Any] = {"config": label or "(all)", "runs": len(members)}
        for m in POOLED_METRICS:
            vals = [r[m] for r in members if isinstance(r.get(m), int | float)]
            if vals:
                mean = sum(vals) / len(vals)
                entry[m] = mean
                entry[m + "_std"] = (sum((v - mean) ** 2 for v in vals) / len(vals)) ** 0.5
                entry[m + "_n"] = len(vals)
        out.append(entry)
    return out


def render(rows: list[dict]) -> tuple[str, list[dict]]:
    """(markdown text, CSV rows) for a list of run rows."""
    keys = swept_keys(rows)
    for row in rows:
        row["overrides"] = _label(row, keys) if keys else " ".join(row["overrides_list"])
    common = sorted({o for row in rows for o in row["overrides_list"]} - {
        o for row in rows for o in row["overrides_list"] if _split_override(o)[0] in keys
    })
    cols = [c for c in RUN_COLUMNS if any(row.get(c) is not None for row in rows) or c in ("run", "status")]
    table = [[_fmt(row.get(c), RUN_COLUMNS[c][1]) for c in cols] for row in rows]
    parts = [f"# Sweep summary ({len(rows)} runs)", ""]
    if common:
        parts += ["Common overrides: `" + " ".join(common) + "`", ""]
    parts += [_markdown([RUN_COLUMNS[c][0] for c in cols], table)]
    failed = [r for r in rows if r["status"] != "done"]
    if failed:
        parts += ["", "Not done:"]
        parts += [f"- run {r['run']}: {r['status']} {r.get('error') or ''}".rstrip() for r in failed]
    if keys and any(k in SEED_KEYS for k in keys):
        groups = pooled(rows, keys)
        if any(g["runs"] > 1 for g in groups):
            metrics = [m for m in POOLED_METRICS if any(m in g for g in groups)]
            header = ["config", "runs"] + [f"{RUN_COLUMNS[m][0]} (mean ± std)" for m in metrics]
            lines = []
            for g in groups:
                cells = [g["config"], str(g["runs"])]
                for m in metrics:
                    fmt = RUN_COLUMNS[m][1]
                    cells.append(f"{_fmt(g[m], fmt)} ± {_fmt(g[m + '_std'], fmt)}" if m in g else "")
                lines.append(cells)
            parts += ["", "## Pooled over seeds", "", _markdown(header, lines)]
    csv_rows = [{c: row.get(c) for c in RUN_COLUMNS} | {"run_dir": row["run_dir"]} for row in rows]
    return "\n".join(parts) + "\n", csv_rows


def write_summary(sweep_dir: str | Path) -> tuple[Path, Path] | None:
    sweep_dir = Path(sweep_dir)
    rows = collect(sweep_dir)
    if not rows:
        log.warning("no run.json under %s: nothing to summarise", sweep_dir)
        return None
    text, csv_rows = render(rows)
    md, csv_path = sweep_dir / "summary.md", sweep_dir / "summary.csv"
    md.write_text(text)
    with open(csv_path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(csv_rows[0]))
        writer.writeheader()
        writer.writerows(csv_rows)
    return md, csv_path


class SweepSummaryCallback(Callback):
    """``hydra.callbacks``: write the sweep's summary when a multirun ends (all jobs returned)."""

    def on_multirun_end(self, config, **kwargs) -> None:
        paths = write_summary(config.hydra.sweep.dir)
        if paths:
            print(paths[0].read_text())
            log.info("sweep summary: %s, %s", *paths)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="tamma-exp summarize", description="(Re)write a sweep's summary table.")
    p.add_argument("sweep_dir", help="a hydra sweep directory (holds one directory per run)")
    args = p.parse_args(argv)
    paths = write_summary(args.sweep_dir)
    if paths is None:
        print(f"tamma-exp summarize: no runs (run.json) under {args.sweep_dir}")
        return 1
    print(paths[0].read_text())
    print(f"wrote {paths[0]} and {paths[1]}")
    return 0
