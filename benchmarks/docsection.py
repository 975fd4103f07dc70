"""Write one benchmark's section of docs/benchmarks.md between its markers, keeping the rest."""

from __future__ import annotations

import os
import platform
import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"


def write_section(name: str, text: str, doc_path: Path = DOC) -> None:
    """Replace what lies between ``<!-- name:start -->`` and ``<!-- name:end -->`` with ``text``
    (appended at the end of the page the first time)."""
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    doc = doc_path.read_text() if doc_path.exists() else "# Benchmarks\n"
    block = f"{start}\n{text.rstrip()}\n{end}"
    if start in doc and end in doc:
        doc = doc[: doc.index(start)] + block + doc[doc.index(end) + len(end):]
    else:
        doc = doc.rstrip() + "\n\n" + block + "\n"
    doc_path.write_text(doc)


def cpu_line() -> str:
    """Model, logical CPUs and the SIMD flags that decide how fast compiled code runs here."""
    info = Path("/proc/cpuinfo")
    text = info.read_text() if info.exists() else ""
    model = re.search(r"model name\s*:\s*(.*)", text)
    flags_line = re.search(r"^flags\s*:\s*(.*)$", text, re.M)
    flags = set(flags_line.group(1).split()) if flags_line else set()
    have = ", ".join(f"{f} {'yes' if f in flags else 'no'}" for f in ("avx2", "avx512f", "amx_tile"))
    name = model.group(1).strip() if model else platform.processor()
    return f"{name}, {os.cpu_count()} logical CPUs; {have}"


def cpu_class() -> str:
    """The SIMD class that decides how fast compiled code runs: amx, avx512, avx2 or base."""
    info = Path("/proc/cpuinfo")
    m = re.search(r"^flags\s*:\s*(.*)$", info.read_text() if info.exists() else "", re.M)
    flags = set(m.group(1).split()) if m else set()
    return next((c for c, f in (("amx", "amx_tile"), ("avx512", "avx512f"), ("avx2", "avx2")) if f in flags), "base")
