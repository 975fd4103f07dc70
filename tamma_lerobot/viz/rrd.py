"""Read a saved rerun recording (``.rrd``) back: which entities it holds, on which frames.

Uses ``rerun.experimental.RrdReader`` (rerun-sdk >= 0.32); older versions fall back to the
``rerun.recording.load_recording`` schema (entity paths only).
"""

from __future__ import annotations

import warnings
from pathlib import Path


def summarize_rrd(path: str | Path, timeline: str = "frame_index") -> dict[str, dict]:
    """``{entity_path: {"static": bool, "rows": int, "frames": sorted list of <timeline> values,
    "components": [...]}}`` of the first recording in ``path`` (properties left out)."""
    path = str(path)
    try:
        from rerun.experimental import RrdReader
    except ImportError:  # rerun < 0.32
        return _summarize_legacy(path)
    out: dict[str, dict] = {}
    reader = RrdReader(path)
    try:
        chunks = reader.store().stream().to_chunks()
    except RuntimeError:  # a file without the footer rerun writes on close (e.g. still open): read it eagerly
        chunks = reader.stream().collect().stream().to_chunks()
    for chunk in chunks:
        entity = str(chunk.entity_path)
        if entity.startswith("/__properties"):
            continue
        e = out.setdefault(entity, {"static": True, "rows": 0, "frames": set(), "components": set()})
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if not n.startswith("rerun.controls")]
        e["rows"] += int(chunk.num_rows)
        e["static"] = e["static"] and bool(chunk.is_static)
        if timeline in names:
            e["frames"].update(int(v) for v in batch.column(timeline).to_pylist() if v is not None)
        e["components"].update(n for n in names if ":" in n)
    for e in out.values():
        e["frames"] = sorted(e["frames"])
        e["components"] = sorted(e["components"])
    return out


def _summarize_legacy(path: str) -> dict[str, dict]:
    import rerun as rr

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        schema = rr.recording.load_recording(path).schema()
    out: dict[str, dict] = {}
    for col in schema.component_columns():
        out.setdefault(col.entity_path, {"static": col.is_static, "rows": None, "frames": [], "components": []})
        out[col.entity_path]["components"].append(col.component)
    return out
