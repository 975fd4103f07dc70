"""The held-out table's driver (benchmarks/bench_tamma_heldout.py): its chunks cover every room once,
its table counts what ran, and episode lines from two commits never make one table."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))


def _args(**kw):
    a = dict(seed=10189, rooms=7, long_rooms=3, tasks=["pick_place", "long"], variants=["ours", "oracle"],
             chunk=5, tag="t")
    a.update(kw)
    return SimpleNamespace(**a)


def _write(path: Path, rows: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))


def test_chunks_cover_each_room_once_and_the_table_counts_what_ran(tmp_path, monkeypatch):
    import bench_tamma_heldout as H

    monkeypatch.setattr(H, "RESULTS", tmp_path)
    a = _args()
    ch = H.chunks(a)
    for v in a.variants:
        for t, n in (("pick_place", 7), ("long", 3)):
            seeds = [s + k for tt, vv, s, m in ch if (tt, vv) == (t, v) for k in range(m)]
            assert seeds == list(range(10189, 10189 + n))
    assert all(m <= 5 for *_, m in ch)
    # pick_place/ours ran whole: 6 of 7, room 10192 failed at the grasp; nothing else ran yet
    for t, v, s, m in ch:
        if (t, v) == ("pick_place", "ours"):
            _write(H.chunk_file(a, t, v, s), [{"seed": s + k, "commit": "abc1234", "success": s + k != 10192,
                                               "policy": {"stage": "grasp", "message": "x"}} for k in range(m)])
    text, complete = H.table(a)
    assert not complete and "incomplete" in text and "abc1234" in text
    assert "| pick_place | 10189-10195 | 6/7 | not run |" in text
    assert "| long | 10189-10191 | not run | not run |" in text
    assert "stage grasp: 10192" in text
    # a chunk from another commit: no table
    t, v, s, m = next(c for c in ch if c[:2] == ("long", "ours"))
    _write(H.chunk_file(a, t, v, s), [{"seed": s + k, "commit": "fff0000", "success": True} for k in range(m)])
    with pytest.raises(SystemExit, match="several commits"):
        H.table(a)


def test_the_driver_refuses_dev_seeds():
    import subprocess

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_tamma_heldout.py"
    out = subprocess.run([sys.executable, str(script), "--seed", "400", "--table-only"], capture_output=True, text=True)
    assert out.returncode != 0 and "test split starts at 10000" in out.stderr
