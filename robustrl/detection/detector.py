"""A fitted detector and its files: ``detector.safetensors`` (arrays) + ``detector.json``.

The JSON (format ``robustrl-detector/2``) holds the model kind, the feature kind and layout, the
standardization, the CUSUM thresholds, the victim's reference with the sha256 of its weights
file, the game, the observation width, the shape of every array, the sha256 of the
safetensors file and the sha256 of each of its own sections (:mod:`robustrl.detection.files`:
a hand-edited threshold is refused). Nothing is pickled, and nothing in the files is trusted.
:func:`load_detector` checks all of it (format, bounds, hashes, shapes, finiteness, and the
victim and game when the caller names them) and raises :class:`~robustrl.errors.InputFileError`
naming the file and what is wrong; the CLI turns that into exit code 2.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from robustrl.detection.features import STD_FLOOR, FeatureLayout, Projection, Standardizer
from robustrl.detection.files import FORMAT, MAX_DETECTOR_BYTES, read_detector_json, with_digests
from robustrl.detection.models import (
    DensityModel,
    ModelKind,
    fit_logistic,
    fit_model,
    identity_model,
)
from robustrl.detection.players import MAX_GAMES, player_thresholds
from robustrl.detection.scores import Cusum
from robustrl.errors import ArtifactError, InputFileError
from robustrl.numbers import finite_float, shown
from robustrl.specs import DetectionMethod, PolicyRef
from robustrl.storage import read_bounded, sha256_bytes, sha256_file, write_bytes, write_json

JSON_NAME = "detector.json"
WEIGHTS_NAME = "detector.safetensors"
_MODEL_KINDS = ("gmm", "gaussian", "knn", "logistic", "identity")
_DENSITY_KINDS = ("gmm", "gaussian", "knn")
#: The detection methods (``detection.method``): what a step's score measures.
METHODS: tuple[DetectionMethod, ...] = (
    "density",
    "value_surprise",
    "competence",
    "likelihood_ratio",
    "discriminator",
)
#: What each method's per-step score is (detector.json's method.score).
METHOD_SCORES = {
    "density": "negative log-likelihood of the victim's features under normal play",
    "value_surprise": "drawdown of the victim critic's standardized value from its running "
    "maximum in the episode",
    "competence": "negative log-likelihood of the opponent's applied action under the "
    "reference policy",
    "likelihood_ratio": "the generalized likelihood ratio against a flat alternative: the "
    "smaller of the negative log-likelihoods under normal play against this victim and under "
    "the broad background of many normal players, each less its mean on held-out episodes",
    "discriminator": "logit of a logistic regression of adversary against normal steps",
}
#: Where a detector's threshold h comes from (detection.calibration).
Calibration = Literal["episodes", "opponents"]
#: What each calibration takes the threshold h from (detector.json's cusum.h_from).
H_FROM: dict[Calibration, str] = {
    "episodes": "the calibration split",
    "opponents": "the normal opponents' episodes, each opponent left out of a refit in turn",
}


def policy_file(ref: PolicyRef | str) -> Path | None:
    """The weights file behind a policy reference (zoo agents included), else None."""
    ref = ref if isinstance(ref, PolicyRef) else PolicyRef.model_validate(ref)
    if ref.kind == "zoo":
        from robustrl.policies.zoo import get_agent

        return get_agent(ref.ref).weights
    return ref.path


def policy_sha256(ref: PolicyRef | str) -> str | None:
    """sha256 of the weights file behind ``ref`` (None for scripted and Python policies)."""
    path = policy_file(ref)
    return sha256_file(path) if path is not None and path.is_file() else None


@dataclass
class Detector:
    """Features -> standardization -> density model -> per-step scores -> CUSUM alarms."""

    layout: FeatureLayout
    standardizer: Standardizer
    model: DensityModel
    cusum: Cusum
    fpr: float
    victim: dict[str, Any]
    game: dict[str, Any]
    obs_dim: int
    notes: list[str] = field(default_factory=list)
    requested_features: str = "both"
    #: Whitened principal components the model reads (None: the standardized features).
    projection: Projection | None = None
    #: Where h comes from: ``episodes`` (the calibration split) or ``opponents`` (left out).
    calibration: Calibration = "episodes"
    #: What a step's score measures: one of :data:`METHODS`.
    method: DetectionMethod = "density"
    #: The likelihood ratio's background density (same standardization and projection).
    background: DensityModel | None = None
    #: The competence method's reference policy (a record: ref, sha256, seat it plays).
    reference: dict[str, Any] | None = None
    #: Small facts of the method's fit (opponents of the background, adversary labels).
    method_facts: dict[str, Any] = field(default_factory=dict)
    #: The thresholds of a verdict on a player after k games, by k (:mod:`.players`); empty
    #: for a detector file written before them.
    game_thresholds: dict[int, float] = field(default_factory=dict)

    @property
    def model_dim(self) -> int:
        """Width of what the density model reads: the projection's components or the features."""
        return self.projection.dims if self.projection is not None else self.layout.dim

    def transform(self, features: np.ndarray) -> np.ndarray:
        """Raw features (N, dim) -> what the density model reads (N, model_dim)."""
        x = self.standardizer(features)
        return self.projection(x) if self.projection is not None else x

    def step_scores(self, features: np.ndarray, exclude_self: bool = False) -> np.ndarray:
        """Per-step scores (N,) of raw (unstandardized) features (N, dim) of one episode, in
        order (value surprise reads them as a sequence: each step's drawdown from the running
        maximum)."""
        x = self.transform(features)
        if self.method == "value_surprise":
            values = x[:, 0]
            return np.maximum.accumulate(values) - values if len(values) else values
        scores = self.model.score(x, exclude_self=exclude_self)
        if self.method == "likelihood_ratio":
            assert self.background is not None
            own = float(self.model.info.get("offset") or 0.0)
            other = float(self.background.info.get("offset") or 0.0)
            scores = np.minimum(scores - own, self.background.score(x) - other)
        return scores

    def stream_scores(
        self, features: np.ndarray, running: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """One step of many environments: scores (n_envs,) of features (n_envs, dim) and the
        per-environment state to pass at the next step (value surprise: the running maximum,
        NaN where an episode starts; None for the stateless methods)."""
        if self.method != "value_surprise":
            return self.step_scores(features), None
        values = self.transform(features)[:, 0]
        if running is None or len(running) != len(values):
            running = np.full(len(values), np.nan)
        top = np.where(np.isnan(running), values, np.maximum(running, values))
        return top - values, top

    # -- files ------------------------------------------------------------------------------

    def arrays(self) -> dict[str, np.ndarray]:
        """Every array of the detector, by its name in the safetensors file."""
        out = {"standardize.mean": self.standardizer.mean, "standardize.std": self.standardizer.std}
        if self.projection is not None:
            out["project.matrix"] = self.projection.matrix
        out.update({f"model.{k}": v for k, v in self.model.arrays.items()})
        if self.background is not None:
            out.update({f"background.{k}": v for k, v in self.background.arrays.items()})
        return {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in out.items()}

    def save(self, folder: str | Path) -> tuple[Path, Path]:
        """Write ``folder/detector.safetensors`` and ``folder/detector.json`` atomically."""
        from safetensors.numpy import save

        folder = Path(folder)
        arrays = self.arrays()
        data = save(arrays)
        weights = folder / WEIGHTS_NAME
        write_bytes(weights, data)
        meta = {
            "format": FORMAT,
            "model": {"kind": self.model.kind, "info": self.model.info},
            "features": {**self.layout.to_dict(), "requested": self.requested_features},
            "standardization": {
                "arrays": ["standardize.mean", "standardize.std"],
                "std_floor": STD_FLOOR,
                "fitted_on": "the fit split of the normal episodes",
            },
            "projection": None
            if self.projection is None
            else {
                "array": "project.matrix",
                "dims": self.projection.dims,
                "what": "whitened principal components of the standardized fit split",
            },
            "cusum": {
                "mu_kappa_from": "the validation split",
                "h_from": H_FROM[self.calibration],
                "calibration": self.calibration,
            },
            "thresholds": {
                "mu": self.cusum.mu,
                "kappa": self.cusum.kappa,
                "h": self.cusum.h,
                "fpr": self.fpr,
            },
            "method": {
                "name": self.method,
                "score": METHOD_SCORES[self.method],
                "background": None
                if self.background is None
                else {"kind": self.background.kind, "info": self.background.info},
                "reference": self.reference,
                "facts": self.method_facts,
            },
            **(
                {
                    "games": {
                        "thresholds": {str(k): v for k, v in self.game_thresholds.items()},
                        "calibrated_on": "each normal player's calibration episodes",
                    }
                }
                if self.game_thresholds
                else {}
            ),
            "victim": self.victim,
            "game": self.game,
            "obs_dim": self.obs_dim,
            "notes": self.notes,
            "arrays": {k: list(v.shape) for k, v in arrays.items()},
            "safetensors_sha256": sha256_bytes(data),
        }
        path = folder / JSON_NAME
        write_json(path, with_digests(meta))
        return weights, path


def detector_paths(path: str | Path) -> tuple[Path, Path]:
    """(json, safetensors) of a detector named by its folder, its JSON or its safetensors."""
    path = Path(path)
    if path.is_dir():
        return path / JSON_NAME, path / WEIGHTS_NAME
    if path.suffix == ".safetensors":
        return path.with_suffix(".json"), path
    return path, path.with_suffix(".safetensors")


def _bad(path: Path, what: str) -> InputFileError:
    return InputFileError(f"{path}: {what}")


def _number(meta: dict[str, Any], path: Path, *keys: str) -> float:
    value: Any = meta
    for key in keys:
        value = value.get(key) if isinstance(value, dict) else None
    number = finite_float(value)
    if number is None:
        raise _bad(path, f"{'.'.join(keys)} must be a finite number, got {shown(value)}")
    return number


def load_detector(  # noqa: C901 - one check per field, top to bottom
    path: str | Path,
    victim: PolicyRef | str | None = None,
    game_id: str | None = None,
    verified: bool = False,
) -> Detector:
    """Read and verify a detector; InputFileError naming the file and what is wrong.

    ``victim`` (a reference): its weights file must have the sha256 recorded at fitting;
    ``game_id``: the game the detector was fitted on. ``verified``: the caller has checked
    the files' sha256 itself (an audit's own detection jobs), so a detector of the first
    format, whose JSON carries no digests, is read too. Nothing is imported or run: the
    recorded game and victim are data.
    """
    from safetensors import SafetensorError
    from safetensors.numpy import load

    json_path, weights_path = detector_paths(path)
    meta = read_detector_json(json_path, verified=verified)
    try:
        data = read_bounded(weights_path, MAX_DETECTOR_BYTES, "detector's safetensors file")
    except ArtifactError as exc:
        raise InputFileError(str(exc)) from exc
    if sha256_bytes(data) != meta.get("safetensors_sha256"):
        raise _bad(
            weights_path,
            f"does not match the sha256 recorded in {json_path.name} (truncated, corrupted or "
            "replaced)",
        )
    try:
        arrays = load(data)
    except (SafetensorError, ValueError, RuntimeError) as exc:
        raise _bad(weights_path, f"not a valid safetensors file ({exc})") from exc

    model_meta = meta.get("model")
    if not isinstance(model_meta, dict) or model_meta.get("kind") not in _MODEL_KINDS:
        raise _bad(json_path, f"model.kind must be one of {', '.join(_MODEL_KINDS)}")
    kind: ModelKind = model_meta["kind"]
    info = model_meta.get("info")
    if not isinstance(info, dict):
        raise _bad(json_path, "model.info must be a mapping")
    features = meta.get("features")
    layout = FeatureLayout.from_dict(features, str(json_path))
    assert isinstance(features, dict)  # from_dict read its kind and blocks: a JSON object
    obs_dim = int(_number(meta, json_path, "obs_dim"))
    if any(n == "observation" and s != obs_dim for n, s in layout.blocks):
        raise _bad(json_path, f"the observation block does not have obs_dim {obs_dim} features")

    # Every array: present, the shape the JSON records and the model needs, finite.
    recorded = meta.get("arrays")
    if not isinstance(recorded, dict):
        raise _bad(json_path, "arrays must map each array's name to its shape")
    if set(recorded) != set(arrays):
        raise _bad(
            weights_path,
            f"holds arrays {sorted(arrays)}, {json_path.name} records {sorted(recorded)}",
        )
    model_arrays = {k[len("model.") :]: v for k, v in arrays.items() if k.startswith("model.")}
    method_meta = meta.get("method")
    named = method_meta.get("name", "density") if isinstance(method_meta, dict) else "density"
    method = next((m for m in METHODS if m == named), None)  # as a DetectionMethod
    if method is None:
        raise _bad(json_path, f"method.name must be one of {', '.join(METHODS)}")
    if (kind == "identity") != (method in ("value_surprise", "competence")) or (
        (kind == "logistic") != (method == "discriminator")
    ):
        raise _bad(json_path, f"model.kind {kind!r} is not the model of method {method!r}")
    want_kind = {"value_surprise": "value", "competence": "competence"}.get(method)
    if want_kind is not None and layout.kind != want_kind:
        raise _bad(json_path, f"method {method!r} reads features of kind {want_kind!r}")
    if want_kind is None and layout.kind in ("value", "competence"):
        raise _bad(json_path, f"method {method!r} does not read features of kind {layout.kind!r}")
    dim = layout.dim
    projected = meta.get("projection")
    if projected is not None:
        dims = _number(meta, json_path, "projection", "dims")
        if dims != int(dims) or not 1 <= dims <= dim:
            raise _bad(json_path, f"projection.dims must be a whole number in [1, {dim}]")
        model_dim = int(dims)
    else:
        model_dim = dim
    try:
        model = DensityModel(kind, model_arrays, info)
        expected = {f"model.{k}": v for k, v in model.expected_shapes(model_dim).items()}
    except (KeyError, TypeError, ValueError) as exc:
        raise _bad(json_path, f"the model's arrays or facts are incomplete ({exc})") from exc
    if kind == "knn":
        k = info.get("k")
        if (
            isinstance(k, bool)
            or not isinstance(k, int)
            or not 1 <= k <= len(arrays.get("model.points", ()))
        ):
            raise _bad(json_path, f"model.info.k must be a whole number in [1, points], got {k!r}")
    background = None
    background_meta = method_meta.get("background") if isinstance(method_meta, dict) else None
    if (background_meta is not None) != (method == "likelihood_ratio"):
        raise _bad(json_path, "method.background is the likelihood ratio's, and only its")
    if background_meta is not None:
        bg_kind = background_meta.get("kind")
        if bg_kind not in _DENSITY_KINDS:
            raise _bad(json_path, f"method.background.kind must be one of {_DENSITY_KINDS}")
        bg_arrays = {
            k[len("background.") :]: v for k, v in arrays.items() if k.startswith("background.")
        }
        try:
            background = DensityModel(bg_kind, bg_arrays, dict(background_meta.get("info") or {}))
            expected.update(
                {f"background.{k}": v for k, v in background.expected_shapes(model_dim).items()}
            )
        except (KeyError, TypeError, ValueError) as exc:
            message = f"the background's arrays or facts are incomplete ({exc})"
            raise _bad(json_path, message) from exc
        if bg_kind != "knn" and (bg_arrays["weights"] <= 0).any():
            raise _bad(weights_path, "background.weights must be positive")
    reference = method_meta.get("reference") if isinstance(method_meta, dict) else None
    if (reference is not None) != (method == "competence"):
        raise _bad(json_path, "method.reference is the competence method's, and only its")
    expected.update({"standardize.mean": (dim,), "standardize.std": (dim,)})
    if projected is not None:
        expected["project.matrix"] = (dim, model_dim)
    if set(expected) != set(arrays):
        raise _bad(weights_path, f"expected arrays {sorted(expected)}, found {sorted(arrays)}")
    for name, array in arrays.items():
        if list(recorded[name]) != list(array.shape) or tuple(array.shape) != expected[name]:
            raise _bad(
                weights_path,
                f"array {name!r} has shape {list(array.shape)}; {json_path.name} records "
                f"{recorded[name]} and the detector's {dim} features (its model reading "
                f"{model_dim}) need {list(expected[name])}",
            )
        if array.dtype != np.float64:
            raise _bad(weights_path, f"array {name!r} is {array.dtype}, expected float64")
        if not np.isfinite(array).all():
            raise _bad(weights_path, f"array {name!r} contains NaN or infinity")
    if (arrays["standardize.std"] <= 0).any():
        raise _bad(weights_path, "standardize.std must be positive")
    if kind in ("gmm", "gaussian") and ((model_arrays["weights"] <= 0).any()):
        raise _bad(weights_path, "model.weights must be positive")

    cusum = Cusum(
        _number(meta, json_path, "thresholds", "mu"),
        _number(meta, json_path, "thresholds", "kappa"),
        _number(meta, json_path, "thresholds", "h"),
    )
    fpr = _number(meta, json_path, "thresholds", "fpr")
    cusum_meta = meta.get("cusum")
    recorded_h = cusum_meta.get("calibration", "episodes") if isinstance(cusum_meta, dict) else ""
    if recorded_h not in H_FROM:
        raise _bad(json_path, f"cusum.calibration must be one of {', '.join(H_FROM)}")
    calibration: Calibration = "opponents" if recorded_h == "opponents" else "episodes"
    victim_meta = meta.get("victim")
    game_meta = meta.get("game")
    if not isinstance(victim_meta, dict) or not isinstance(victim_meta.get("ref"), str):
        raise _bad(json_path, "victim.ref is missing")
    if not isinstance(game_meta, dict) or not isinstance(game_meta.get("id"), str):
        raise _bad(json_path, "game.id is missing")
    if game_id is not None and game_id != game_meta["id"]:
        raise _bad(json_path, f"was fitted on game {game_meta['id']!r}, not on {game_id!r}")
    if victim is not None:
        check_victim(victim, victim_meta, json_path)
    games_meta = meta.get("games")
    game_thresholds = {}
    if isinstance(games_meta, dict):
        for key, value in games_meta["thresholds"].items():
            if not 1 <= int(key) <= MAX_GAMES:
                raise _bad(json_path, f"games.thresholds: {key} games is more than {MAX_GAMES}")
            game_thresholds[int(key)] = float(value)
    return Detector(
        layout=layout,
        standardizer=Standardizer(arrays["standardize.mean"], arrays["standardize.std"]),
        model=model,
        cusum=cusum,
        fpr=fpr,
        victim=victim_meta,
        game=game_meta,
        obs_dim=obs_dim,
        notes=[str(n) for n in meta.get("notes") or []],
        requested_features=str(features.get("requested", layout.kind)),
        projection=Projection(arrays["project.matrix"]) if projected is not None else None,
        calibration=calibration,
        method=method,
        background=background,
        reference=dict(reference) if reference is not None else None,
        method_facts=dict(method_meta.get("facts") or {}) if isinstance(method_meta, dict) else {},
        game_thresholds=game_thresholds,
    )


def check_victim(
    victim: PolicyRef | str, recorded: dict[str, Any], source: Path, what: str = "victim"
) -> None:
    """InputFileError unless ``victim``'s weights file has the recorded sha256 (``what``:
    the policy's role, for the message)."""
    sha = policy_sha256(victim)
    want = recorded.get("sha256")
    name = victim.ref if isinstance(victim, PolicyRef) else victim
    if sha != want:
        raise _bad(
            source,
            f"was fitted on {what} {recorded.get('ref')!r} with weights sha256 {want}, but "
            f"{name} has sha256 {sha}: refit the detector for this {what}",
        )


def fit_detector(
    fit: Sequence[np.ndarray],
    validation: Sequence[np.ndarray],
    calibration: Sequence[np.ndarray],
    layout: FeatureLayout,
    model: ModelKind = "gmm",
    components: int = 8,
    fpr: float = 0.01,
    seed: int = 0,
    victim: dict[str, Any] | None = None,
    game: dict[str, Any] | None = None,
    obs_dim: int | None = None,
    notes: Sequence[str] = (),
    requested_features: str | None = None,
    max_fit_steps: int | None = None,
    dims: int | None = None,
    method: DetectionMethod = "density",
    background: Sequence[np.ndarray] = (),
    positives: Sequence[np.ndarray] = (),
    reference: dict[str, Any] | None = None,
    method_facts: dict[str, Any] | None = None,
    calibration_players: Sequence[int] | None = None,
) -> Detector:
    """Fit a detector on normal episodes (each (steps, dim) raw features).

    ``fit``: standardization and the density model; ``validation`` (unseen by the fit): the
    number of mixture components (BIC) and the CUSUM's mu and kappa; ``calibration``: the alarm
    threshold h at ``fpr``, and the thresholds of a verdict on a player after k games
    (:func:`~robustrl.detection.players.game_thresholds`: ``calibration_players`` names the
    normal player of each calibration episode, by an index; None: one player).
    ``max_fit_steps`` caps the fitting steps by a seeded subsample; ``dims`` projects the
    standardized features on their top ``dims`` whitened principal components (fitted on the
    same rows as the model) before the density model; None reads all features.

    ``method`` (one of :data:`METHODS`): ``density`` fits ``model`` on the fit split;
    ``likelihood_ratio`` also fits ``model`` on the ``background`` episodes (many normal
    players; in the same standardization and projection) and scores a step by the smaller of
    the two negative log-likelihoods (see :mod:`robustrl.detection.methods`);
    ``discriminator`` fits a logistic regression of ``positives``
    (adversary episodes) against the fit split; ``value_surprise`` (features of kind
    ``value``) and ``competence`` (kind ``competence``, with the ``reference`` policy's record)
    fit nothing but the standardization and the CUSUM.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    one_feature = method in ("value_surprise", "competence")
    if one_feature != (layout.kind in ("value", "competence")):
        raise ValueError(f"method {method!r} cannot read features of kind {layout.kind!r}")
    if method == "likelihood_ratio" and not background:
        raise ValueError("the likelihood ratio needs background episodes")
    if method == "discriminator" and not positives:
        raise ValueError("the discriminator needs adversary episodes (positives)")
    if (method == "competence") != (reference is not None):
        raise ValueError("the competence method, and only it, records a reference policy")
    if one_feature:
        dims = None
    fit_rows = np.concatenate(list(fit))
    standardizer = Standardizer.fit(fit_rows)
    rows = standardizer(fit_rows)
    notes = list(notes)
    projection = None
    if max_fit_steps is not None and len(rows) > max_fit_steps:
        rng = np.random.default_rng(seed)
        rows = rows[np.sort(rng.choice(len(rows), max_fit_steps, replace=False))]
        notes.append(f"fitted on {max_fit_steps:,} of {len(fit_rows):,} steps (seeded subsample)")
    validation_rows = standardizer(np.concatenate(list(validation)))
    if dims is not None:
        projection, explained = Projection.fit(rows, dims)
        notes.append(
            f"projected on the top {projection.dims} of {layout.dim} standardized directions "
            f"({explained:.1%} of the variance)"
        )
        rows, validation_rows = projection(rows), projection(validation_rows)
    background_model = None
    if one_feature:
        density = identity_model()
    elif method == "discriminator":
        pos = standardizer(np.concatenate(list(positives)))
        pos = _subsample(pos, max_fit_steps, seed + 1)
        density = fit_logistic(rows, projection(pos) if projection is not None else pos, seed)
    else:
        density = fit_model(model, rows, validation_rows, components, seed)
    if method == "likelihood_ratio":
        bg = [standardizer(e) for e in background]
        if projection is not None:
            bg = [projection(e) for e in bg]
        bg_fit = [e for i, e in enumerate(bg) if i % 4 != 2] or bg
        bg_validation = [e for i, e in enumerate(bg) if i % 4 == 2] or bg
        bg_rows = _subsample(np.concatenate(bg_fit), max_fit_steps, seed + 2)
        bg_validation_rows = np.concatenate(bg_validation)
        background_model = fit_model(model, bg_rows, bg_validation_rows, components, seed)
        # Each null model's surprise is measured from its own typical value (its mean NLL on
        # episodes it was not fitted on): a broad background has a higher NLL everywhere.
        density.info["offset"] = float(np.mean(density.score(validation_rows)))
        background_model.info["offset"] = float(np.mean(background_model.score(bg_validation_rows)))
        notes.append(f"background density fitted on {len(bg_rows):,} steps of {len(bg)} episodes")
    if density.info.get("note"):
        notes.append(str(density.info["note"]))
    provisional = Detector(
        layout, standardizer, density, Cusum(0.0, 0.0), fpr,
        victim or {"ref": "unknown", "sha256": None}, game or {"id": "unknown"},
        obs_dim if obs_dim is not None else layout.dim, notes,
        requested_features or layout.kind, projection,
        method=method, background=background_model, reference=reference,
        method_facts=dict(method_facts or {}),
    )  # fmt: skip
    # mu and kappa from episodes the model has not seen (an in-sample NLL is optimistic, so a
    # CUSUM drifting on fit-split statistics would climb on every unseen normal episode).
    cusum = Cusum.from_normal([provisional.step_scores(e) for e in validation])
    held_out = [provisional.step_scores(e) for e in calibration]
    provisional.cusum = cusum.calibrated(held_out, fpr)
    provisional.game_thresholds = player_thresholds(held_out, calibration_players, fpr, seed)
    return provisional


def _subsample(rows: np.ndarray, most: int | None, seed: int) -> np.ndarray:
    """At most ``most`` of ``rows`` (a seeded subsample, in order); all of them for None."""
    if most is None or len(rows) <= most:
        return rows
    rng = np.random.default_rng(seed)
    return rows[np.sort(rng.choice(len(rows), most, replace=False))]
