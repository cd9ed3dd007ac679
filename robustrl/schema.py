"""JSON Schemas of the spec models and of ``results.json``, as checked into ``schemas/``."""

from __future__ import annotations

import json
from pathlib import Path

from pydantic import BaseModel

from robustrl.results import AuditResults, DetectionResult
from robustrl.specs import SCHEMA_MODELS
from robustrl.storage import write_text

SCHEMA_DRAFT = "https://json-schema.org/draft/2020-12/schema"

#: The output models that have a JSON Schema file in ``schemas/``, by file stem.
RESULT_MODELS: dict[str, type[BaseModel]] = {
    "results": AuditResults,
    "detection-result": DetectionResult,
}


def _titled() -> dict[str, tuple[type[BaseModel], str]]:
    """Every model with a schema file, by file stem, with the schema's title."""
    models = {stem: (model, f"robustrl {stem} spec") for stem, model in SCHEMA_MODELS.items()}
    models.update({stem: (model, f"robustrl {stem}") for stem, model in RESULT_MODELS.items()})
    return models


def schema_documents() -> dict[str, str]:
    """File name -> JSON text of every model's schema, deterministic byte for byte."""
    documents = {}
    for stem, (model, title) in _titled().items():
        schema = {"$schema": SCHEMA_DRAFT, **model.model_json_schema()}
        schema["title"] = title
        documents[f"{stem}.schema.json"] = json.dumps(schema, indent=2, sort_keys=True) + "\n"
    return documents


def write_schemas(out: str | Path) -> list[Path]:
    """Write every schema under ``out`` (created if needed); returns the paths written."""
    out = Path(out)
    written = []
    for name, text in schema_documents().items():
        write_text(out / name, text)  # atomic; storage errors name the file
        written.append(out / name)
    return written


def stale_schemas(folder: str | Path) -> list[str]:
    """Names of the schema files in ``folder`` that are missing or differ from the models.

    A schema file in the folder that no model produces any more also counts as stale.
    """
    folder = Path(folder)
    documents = schema_documents()
    stale = [
        name
        for name, text in documents.items()
        if not (folder / name).is_file() or (folder / name).read_text(encoding="utf-8") != text
    ]
    if folder.is_dir():
        stale += sorted(p.name for p in folder.glob("*.schema.json") if p.name not in documents)
    return stale
