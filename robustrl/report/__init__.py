"""The audit report: results rendered as ``report.html``, ``report.md`` and ``results.json``.

Every renderer takes an :class:`~robustrl.results.AuditResults` (or a mapping, validated into
one first: one that does not fit is an ArtifactError naming its source and the first field).
``report.html`` is one self-contained file (inline CSS, inline SVG plots, PNG frames as data
URIs, no JavaScript, no external URL); ``report.md`` carries the same text and tables; and
``results.json`` is the results, pretty-printed. Sections whose stage did not run
(``defense``, ``saliency``, ``filmstrip`` set to null) say "not run".
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from robustrl.report.html import render_html
from robustrl.report.markdown import render_markdown
from robustrl.report.model import coerce
from robustrl.results import AuditResults
from robustrl.storage import read_json, write_text

__all__ = [
    "FILENAMES",
    "read_results",
    "render_html",
    "render_json",
    "render_markdown",
    "write_report",
]

#: The file written for each format.
FILENAMES = {"html": "report.html", "md": "report.md", "json": "results.json"}


def render_json(results: AuditResults | Mapping[str, Any], source: str | Path = "results") -> str:
    """``results`` as pretty JSON (two-space indent, the models' key order, trailing newline)."""
    data = coerce(results, source).model_dump(mode="json")
    return json.dumps(data, indent=2, ensure_ascii=False) + "\n"


def read_results(path: str | Path) -> AuditResults:
    """A ``results.json`` file as :class:`AuditResults`.

    ArtifactError naming the file when it is missing, not JSON, or does not fit the models (a
    run of an older robustrl: the message names the first field that does not fit).
    """
    return coerce(read_json(path, "results file"), path)


def write_report(
    results: AuditResults | Mapping[str, Any],
    out: Path | str,
    formats: Sequence[str] = ("html", "md", "json"),
) -> list[Path]:
    """Write the report of ``results`` into the folder ``out``; returns the written paths.

    ``formats`` picks among ``"html"`` (``report.html``), ``"md"`` (``report.md``) and
    ``"json"`` (``results.json``). A mapping is validated first (an ArtifactError naming
    ``out/results.json`` when it does not fit). Every file is rendered first, then written
    atomically, so a reader never sees a partial file and nothing is written for results that
    do not validate.
    """
    if isinstance(formats, str):
        formats = (formats,)
    unknown = [f for f in formats if f not in FILENAMES]
    if unknown:
        raise ValueError(f"unknown report format(s) {unknown}; choose from {sorted(FILENAMES)}")
    folder = Path(out)
    typed = coerce(results, folder / FILENAMES["json"])
    renderers = {"html": render_html, "md": render_markdown, "json": render_json}
    wanted = list(dict.fromkeys(formats))
    texts = {fmt: renderers[fmt](typed) for fmt in wanted}
    written = []
    for fmt in wanted:
        path = folder / FILENAMES[fmt]
        write_text(path, texts[fmt])  # atomic; a full disk is a StorageError naming the path
        written.append(path)
    return written
