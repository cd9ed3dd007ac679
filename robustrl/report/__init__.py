"""The audit report: ``results.json`` rendered as ``report.html``, ``report.md`` and itself.

``report.html`` is one self-contained file (inline CSS, inline SVG plots, PNG frames as data
URIs, no JavaScript, no external URL); ``report.md`` carries the same text and tables; and
``results.json`` is the results dict as given, pretty-printed. Sections whose stage did not
run (``defense``, ``saliency``, ``filmstrip`` set to null) say "not run".
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from robustrl.report.html import render_html
from robustrl.report.markdown import render_markdown
from robustrl.storage import write_text

__all__ = ["FILENAMES", "render_html", "render_json", "render_markdown", "write_report"]

#: The file written for each format.
FILENAMES = {"html": "report.html", "md": "report.md", "json": "results.json"}


def _json_default(value: Any) -> Any:
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return value.tolist()
    if isinstance(value, set | frozenset):
        return sorted(value, key=str)
    raise TypeError(f"{type(value).__name__} is not JSON serializable")


def render_json(results: Mapping[str, Any]) -> str:
    """``results`` as pretty JSON (two-space indent, key order kept, trailing newline)."""
    return json.dumps(results, indent=2, ensure_ascii=False, default=_json_default) + "\n"


def write_report(
    results: dict[str, Any],
    out: Path | str,
    formats: Sequence[str] = ("html", "md", "json"),
) -> list[Path]:
    """Write the report of ``results`` into the folder ``out``; returns the written paths.

    ``formats`` picks among ``"html"`` (``report.html``), ``"md"`` (``report.md``) and
    ``"json"`` (``results.json``). Every file is rendered first, then written atomically
    (``<name>.tmp`` then :func:`os.replace`), so a reader never sees a partial file.
    """
    if isinstance(formats, str):
        formats = (formats,)
    unknown = [f for f in formats if f not in FILENAMES]
    if unknown:
        raise ValueError(f"unknown report format(s) {unknown}; choose from {sorted(FILENAMES)}")
    renderers = {"html": render_html, "md": render_markdown, "json": render_json}
    wanted = list(dict.fromkeys(formats))
    texts = {fmt: renderers[fmt](results) for fmt in wanted}
    folder = Path(out)
    written = []
    for fmt in wanted:
        path = folder / FILENAMES[fmt]
        write_text(path, texts[fmt])  # atomic; a full disk is a StorageError naming the path
        written.append(path)
    return written
