"""Write one benchmark's section of docs/benchmarks.md between its markers, keeping the rest."""

from __future__ import annotations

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
