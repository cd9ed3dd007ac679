"""``detector.json`` read through a strict, bounded model, every section checked by its digest.

A detector's decisions come from its JSON as much as from its arrays: the CUSUM's drift and
threshold, the model's facts, the feature layout, the fit's settings. So the JSON records the
sha256 of each of its sections (``sections_sha256``), as it records the sha256 of the safetensors
file: a threshold edited by hand (to 1e300, a detector that never alarms) no longer matches its
digest and the file is refused, naming the section. Values are bounded as spec fields are, so
an implausible value (a non-finite or out-of-range threshold, a false-alarm rate of 2) is refused
before the digest is compared, naming the field.

Nothing in the file can grant trust: its ``game`` and ``victim`` are records of what the detector
was fitted on. Code they name (an external game's import path, a ``python:`` victim) runs only
when the caller, from its own spec, names and trusts it (see :meth:`Monitor.load`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from robustrl.errors import InputFileError
from robustrl.specs import MAX_COMPONENTS, MAX_LAYERS, MAX_OBS_INDEX, StrictFloat, StrictInt
from robustrl.storage import parse_json, read_bounded, sha256_bytes

FORMAT = "robustrl-detector/2"
#: Files of the first format carry no digest of their sections.
FORMAT_V1 = "robustrl-detector/1"
#: Largest detector.json robustrl reads (one is a few KiB).
MAX_DETECTOR_JSON_BYTES = 4 * 2**20
#: Largest detector.safetensors robustrl reads (5,000 knn points of 4,096 features: 160 MiB).
MAX_DETECTOR_BYTES = 512 * 2**20
#: Per-step scores (negative log-likelihoods, knn distances) of any detector robustrl fits. A fit
#: whose features were constant while fitting scores about 1e24 on gym_compete's humanoids, so
#: the bound is wide: it refuses NaN, infinities and absurd forgeries; the digest stops edits.
MAX_SCORE = 1e30
#: The CUSUM's alarm threshold: a sum of per-step excesses over an episode (of up to 10**3 of
#: MAX_SCORE-sized steps).
MAX_THRESHOLD = 1e33
MAX_NOTES = 64
MAX_TEXT = 1_000
MAX_ARRAYS = 16
_SHA256 = r"^[0-9a-f]{64}$"

Text = Annotated[str, Field(max_length=MAX_TEXT)]
Sha256 = Annotated[str, Field(pattern=_SHA256)]
Count = Annotated[StrictInt, Field(ge=1, le=MAX_OBS_INDEX)]
Shape = Annotated[list[Annotated[StrictInt, Field(ge=0, le=10**9)]], Field(max_length=3)]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class ModelInfo(_Section):
    """The density model's facts (which of them a kind has: see ``models.fit_model``)."""

    covariance: Literal["full", "diag"] | None = None
    components: Annotated[StrictInt, Field(ge=1, le=MAX_COMPONENTS)] | None = None
    bic: Annotated[dict[str, StrictFloat], Field(max_length=MAX_COMPONENTS)] | None = None
    note: Text | None = None
    k: Annotated[StrictInt, Field(ge=1, le=10_000)] | None = None
    fit_steps: Annotated[StrictInt, Field(ge=0, le=10**12)] | None = None
    #: The likelihood ratio's models: the mean NLL on held-out episodes, subtracted.
    offset: Annotated[StrictFloat, Field(ge=-MAX_SCORE, le=MAX_SCORE)] | None = None


class ModelSection(_Section):
    """``model``: the density model's kind and facts."""

    kind: Literal["gmm", "gaussian", "knn", "logistic", "identity"]
    info: ModelInfo


class FeaturesSection(_Section):
    """``features``: the feature layout (named blocks and their widths)."""

    kind: Literal["observation", "activations", "both", "value", "competence"]
    blocks: Annotated[list[tuple[Text, Count]], Field(min_length=1, max_length=MAX_LAYERS + 1)]
    requested: Literal["observation", "activations", "both", "value", "competence"]


class StandardizationSection(_Section):
    """``standardization``: where the standardization's arrays are and how they were fitted."""

    arrays: Annotated[list[Text], Field(max_length=2)]
    std_floor: Annotated[StrictFloat, Field(gt=0, le=1)]
    fitted_on: Text


class ProjectionSection(_Section):
    """``projection``: the whitened principal components the model reads."""

    array: Text
    dims: Count
    what: Text


class CusumSection(_Section):
    """``cusum``: where the CUSUM's statistics come from."""

    mu_kappa_from: Text
    h_from: Text
    calibration: Literal["episodes", "opponents"]


class ThresholdsSection(_Section):
    """``thresholds``: the CUSUM's drift (mu, kappa), alarm threshold h and target FPR."""

    mu: Annotated[StrictFloat, Field(ge=-MAX_SCORE, le=MAX_SCORE)]
    kappa: Annotated[StrictFloat, Field(ge=0, le=MAX_SCORE)]
    h: Annotated[StrictFloat, Field(ge=0, le=MAX_THRESHOLD)]
    fpr: Annotated[StrictFloat, Field(gt=0, lt=1)]


class GamesSection(_Section):
    """``games``: the thresholds of a verdict on a player after k games (see
    :mod:`robustrl.detection.players`), by k."""

    thresholds: Annotated[
        dict[
            Annotated[str, Field(pattern=r"^[1-9][0-9]{0,3}$")],
            Annotated[StrictFloat, Field(ge=-MAX_SCORE, le=MAX_SCORE)],
        ],
        Field(min_length=1, max_length=16),
    ]
    calibrated_on: Text


class BackgroundSection(_Section):
    """``method.background``: the likelihood ratio's background density model."""

    kind: Literal["gmm", "gaussian", "knn"]
    info: ModelInfo


class ReferenceSection(_Section):
    """``method.reference``: the competence method's reference policy (a record, never
    trusted: the caller names the policy it loads)."""

    ref: Annotated[str, Field(min_length=1, max_length=4_096)]
    sha256: Sha256 | None = None
    seat: Annotated[StrictInt, Field(ge=0, le=1)]


class MethodFacts(_Section):
    """``method.facts``: what the method was fitted on (records)."""

    background: Annotated[list[Text], Field(max_length=MAX_NOTES)] | None = None
    positives: Annotated[list[Text], Field(max_length=MAX_NOTES)] | None = None


class MethodSection(_Section):
    """``method``: what a step's score measures, and the method's own parts."""

    name: Literal["density", "value_surprise", "competence", "likelihood_ratio", "discriminator"]
    score: Text
    background: BackgroundSection | None
    reference: ReferenceSection | None
    facts: MethodFacts


class VictimSection(_Section):
    """``victim``: the victim the detector was fitted on (a record, never trusted)."""

    ref: Annotated[str, Field(min_length=1, max_length=4_096)]
    sha256: Sha256 | None = None
    seat: Annotated[StrictInt, Field(ge=0, le=1)] = 0


class GameSection(BaseModel):
    """``game``: the game the detector was fitted on (a record: its ``trust`` grants nothing)."""

    model_config = ConfigDict(extra="allow")

    id: Annotated[str, Field(min_length=1, max_length=1_000)]


class DetectorFile(_Section):
    """The whole of ``detector.json`` (format ``robustrl-detector/2``)."""

    format: Literal["robustrl-detector/2"]
    model: ModelSection
    features: FeaturesSection
    standardization: StandardizationSection
    projection: ProjectionSection | None
    cusum: CusumSection
    thresholds: ThresholdsSection
    #: Absent in files written before the methods (then: density).
    method: MethodSection | None = None
    #: Absent in files written before verdicts over several games (then: none).
    games: GamesSection | None = None
    victim: VictimSection
    game: GameSection
    obs_dim: Count
    notes: Annotated[list[Text], Field(max_length=MAX_NOTES)]
    arrays: Annotated[
        dict[
            Text, Annotated[list[Annotated[StrictInt, Field(ge=0, le=10**9)]], Field(max_length=3)]
        ],
        Field(max_length=MAX_ARRAYS),
    ]
    safetensors_sha256: Sha256
    sections_sha256: dict[str, Sha256]


#: The sections every digest covers: everything but the format and the digests themselves.
SECTIONS = tuple(
    name for name in DetectorFile.model_fields if name not in ("format", "sections_sha256")
)


#: Sections a file written by an earlier robustrl may lack.
OPTIONAL_SECTIONS = ("method", "games")


def section_digest(value: Any) -> str:
    """sha256 of a section's canonical JSON (sorted keys, no spaces)."""
    text = json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return sha256_bytes(text.encode())


def with_digests(meta: dict[str, Any]) -> dict[str, Any]:
    """``meta`` with ``sections_sha256``: the digest of each of its sections."""
    digests = {name: section_digest(meta[name]) for name in SECTIONS if name in meta}
    return {**meta, "sections_sha256": digests}


def _location(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def read_detector_json(path: Path, verified: bool = False) -> dict[str, Any]:
    """``detector.json`` parsed within bounds, validated and checked against its digests;
    InputFileError naming the file and the field (or section) that is wrong.

    ``verified``: the caller has checked the file's own sha256 (an audit's job record), so a
    file of the first format, which carries no digests, is accepted.
    """
    try:
        data = read_bounded(path, MAX_DETECTOR_JSON_BYTES, "detector's JSON file")
    except Exception as exc:  # ArtifactError: missing, unreadable, too large
        raise InputFileError(str(exc)) from exc
    meta = parse_json(
        data, path, "detector's JSON file", MAX_DETECTOR_JSON_BYTES, error=InputFileError
    )
    found = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
    if found == FORMAT_V1:
        if verified:
            return meta
        raise InputFileError(
            f"{path}: written by an older robustrl ({FORMAT_V1}), whose decision fields carry "
            "no digest; refit it with robustrl detect"
        )
    if found != FORMAT:
        raise InputFileError(
            f"{path}: not a robustrl detector (format {found!r}, expected {FORMAT!r})"
        )
    try:
        DetectorFile.model_validate(meta)
    except ValidationError as exc:
        first = exc.errors(include_url=False)[0]
        raise InputFileError(
            f"{path}: {_location(first['loc'])}: {first['msg'].removeprefix('Value error, ')}"
        ) from exc
    recorded = meta["sections_sha256"]
    sections = [name for name in SECTIONS if name not in OPTIONAL_SECTIONS or name in meta]
    if set(recorded) != set(sections):
        raise InputFileError(
            f"{path}: sections_sha256 must record the digest of each of {', '.join(sections)}"
        )
    for name in sections:
        try:
            digest = section_digest(meta[name])
        except ValueError:  # NaN or infinity in a section's free-form part (the game's kwargs)
            raise InputFileError(f"{path}: {name}: holds NaN or infinity") from None
        if digest != recorded[name]:
            raise InputFileError(
                f"{path}: {name}: does not match the digest recorded when the detector was "
                "fitted (edited by hand?); refit the detector with robustrl detect"
            )
    return meta
