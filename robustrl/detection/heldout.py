"""The evaluation that decides: every detection method scored on opponents no fit ever saw.

Players come in four roles:

- ``pool``: the normal pool every method is fitted and calibrated on (their fitting episodes,
  split by index i as ``robustrl detect`` splits them: i mod 4 in {0, 1} fit, 2 validation,
  3 calibration of the alarm threshold at ``fpr``);
- ``background``: further normal players the likelihood ratio's broad background adds to the
  pool (never scored, never a held-out player);
- ``heldout``: normal players that are in no fit of any method: every AUROC's negatives and
  the false alarms that matter;
- ``adversary``: an attack's adversary, with its attack ``method`` and whether it is a
  ``fresh`` seed. The discriminator, the one method that sees adversaries, is fitted in folds
  (leave one attack method out): the adversaries of each method are scored by a discriminator
  fitted on the other methods' (non-fresh) adversaries only; fresh-seed adversaries by one
  fitted on every non-fresh adversary. The unsupervised methods see no adversary at all.

Every player plays ``episodes`` fitting episodes (pool, background, adversaries) from the seed
``seed`` on and ``episodes`` scored episodes from ``seed + SCORE_SEED_OFFSET`` on (the same
start states for every player, none of them a fitting one); a victim that samples its moves
(``victim_deterministic=False``: a board game without chance, where two deterministic players
play the same game every time) draws them from torch's generator seeded with each batch's
seed. Per method and per adversary: the
episode AUROC against the pooled held-out normals' episodes and against each held-out normal
alone, with percentile bootstrap intervals, the TPR at the calibrated threshold, and the time
to detection; per held-out normal player, its false alarm rate with a Wilson interval.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import torch

from robustrl.detection.detector import METHODS, Detector, fit_detector
from robustrl.detection.features import FeatureLayout
from robustrl.detection.methods import STATE_METHODS, method_layout, trace_features
from robustrl.detection.metrics import alarm_rate, auroc, auroc_interval, time_to_detection
from robustrl.detection.players import first_flag
from robustrl.detection.run import SCORE_SEED_OFFSET, SPLIT_OF, games_verdicts
from robustrl.detection.traces import Trace, collect_traces
from robustrl.evaluation.matches import evaluation_game
from robustrl.policies.actor_critic import ActorCritic
from robustrl.policies.io import load_policy
from robustrl.specs import GameSpec, PolicyRef

Role = Literal["pool", "background", "heldout", "adversary"]
#: Format of the result dictionary.
FORMAT = "robustrl-detection-heldout/1"


@dataclass(frozen=True)
class Player:
    """One opponent of the study: its label, reference, role and how it plays."""

    label: str
    ref: str
    role: Role
    deterministic: bool = True
    method: str | None = None  # adversaries: the attack method
    fresh: bool = False  # adversaries: a seed no discriminator fold was fitted on


@dataclass
class Played:
    """A player's traces: fitting episodes (pool, background, adversaries) and scored ones."""

    player: Player
    fitting: list[Trace] = field(default_factory=list)
    scored: list[Trace] = field(default_factory=list)


@dataclass
class Settings:
    """The study's settings (every method's detector uses them)."""

    episodes: int = 100
    seed: int = 0
    fpr: float = 0.05
    features: str = "both"
    model: str = "gmm"
    components: int = 8
    dims: int | None = 13
    max_fit_steps: int = 20_000
    confidence: float = 0.95
    methods: tuple[str, ...] = METHODS
    victim_deterministic: bool = True


def play(
    game: GameSpec,
    seat: int,
    victim_ref: str,
    players: list[Player],
    settings: Settings,
    log: Callable[[str], None] = lambda message: None,
) -> list[Played]:
    """Play every player's fitting and scored episodes against the victim."""
    out = []
    for player in players:
        played = Played(player)
        kinds = [True] if player.role == "heldout" else [False, True]
        if player.role == "background":
            kinds = [False]
        for scored in kinds:
            seed = settings.seed + (SCORE_SEED_OFFSET if scored else 0)
            with evaluation_game(game, settings.episodes, seed) as g:
                victim = load_policy(PolicyRef(ref=victim_ref), g, seat)
                theirs = load_policy(PolicyRef(ref=player.ref), g, 1 - seat, seed=seed + 1)
                torch.manual_seed(seed)  # sampled moves: the same for the same arguments
                traces = collect_traces(
                    g, seat, victim.actor, theirs.actor, settings.episodes, seed,
                    deterministic=settings.victim_deterministic,
                    opponent_deterministic=player.deterministic,
                )  # fmt: skip
            (played.scored if scored else played.fitting).extend(traces)
        log(f"heldout: played {player.label} ({player.role})")
        out.append(played)
    return out


def _splits(episodes_of: list[list[np.ndarray]]) -> tuple[dict[str, list[np.ndarray]], list[int]]:
    """Every player's episodes split by index (:data:`SPLIT_OF`), and the player (its index)
    of each calibration episode, in the calibration split's order."""
    split: dict[str, list[np.ndarray]] = {name: [] for name in SPLIT_OF}
    calibration_players = []
    for player, episodes in enumerate(episodes_of):
        for i, episode in enumerate(episodes):
            name = SPLIT_OF[i % len(SPLIT_OF)]
            split[name].append(episode)
            if name == "calibration":
                calibration_players.append(player)
    return split, calibration_players


@dataclass
class Fold:
    """One fitted detector and the adversaries (labels) it scores."""

    detector: Detector
    adversaries: list[str]
    name: str


def fit_folds(
    method: str,
    played: list[Played],
    layout: FeatureLayout,
    features_of: Callable[[list[Trace]], list[np.ndarray]],
    settings: Settings,
    reference: dict[str, Any] | None,
) -> list[Fold]:
    """The detectors of ``method``: one for the unsupervised methods, one per left-out attack
    method (and one for the fresh seeds) for the discriminator."""
    pool = [features_of(p.fitting) for p in played if p.player.role == "pool"]
    split, calibration_players = _splits(pool)
    kw: dict[str, Any] = {
        "model": settings.model,
        "components": settings.components,
        "fpr": settings.fpr,
        "seed": settings.seed,
        "max_fit_steps": settings.max_fit_steps,
        "dims": settings.dims if method in STATE_METHODS else None,
        "method": method,
        "calibration_players": calibration_players,
    }
    adversaries = [p for p in played if p.player.role == "adversary"]
    if method == "likelihood_ratio":
        background = [p for p in played if p.player.role == "background"]
        kw["background"] = [e for p in background for e in features_of(p.fitting)] + [
            e for episodes in pool for e in episodes
        ]
        kw["method_facts"] = {"background": [p.player.label for p in background]}
    if method == "competence":
        kw["reference"] = reference
    if method != "discriminator":
        detector = fit_detector(
            split["fit"], split["validation"], split["calibration"], layout, **kw
        )
        return [Fold(detector, [p.player.label for p in adversaries], "all")]
    folds = []
    trained = [p for p in adversaries if not p.player.fresh]
    methods = sorted({str(p.player.method) for p in trained})
    groups: list[tuple[str, list[Played], str | None]] = [
        (m, [p for p in trained if p.player.method != m], m) for m in methods
    ]
    groups.append(("fresh seeds", trained, None))
    for name, positives, left_out in groups:
        scored = [
            p.player.label
            for p in adversaries
            if (
                p.player.fresh
                if left_out is None
                else (p.player.method == left_out and not p.player.fresh)
            )
        ]
        if not scored or not positives:
            continue
        detector = fit_detector(
            split["fit"], split["validation"], split["calibration"], layout,
            positives=[e for p in positives for e in features_of(p.fitting)],
            method_facts={"positives": [p.player.label for p in positives]},
            **kw,
        )  # fmt: skip
        folds.append(Fold(detector, scored, f"without {name}"))
    return folds


def _episode_rows(detector: Detector, features: list[np.ndarray]) -> tuple[np.ndarray, list]:
    steps = [detector.step_scores(e) for e in features]
    return np.array([s.mean() for s in steps]), [detector.cusum.first_alarm(s) for s in steps]


def _interval(values: tuple[float, float]) -> list[float]:
    return [round(float(v), 4) for v in values]


def _game_rows(
    fold: Fold,
    heldout: list[str],
    scores: dict[str, np.ndarray],
    confidence: float,
    by_label: dict[str, Played],
) -> list[dict[str, Any]]:
    """A fold's verdicts on players after k games, for each k its detector records: each
    held-out normal's and each adversary's share of flagged blocks of k consecutive scored
    episodes (``scores``: each player's episode scores; the verdicts of ``robustrl detect``,
    :func:`~robustrl.detection.run.games_verdicts`), and the game a watch sliding over all its
    scored episodes first flags it at (``first_flag``)."""
    verdicts = {
        label: games_verdicts(fold.detector, scores[label], confidence) or []
        for label in heldout + fold.adversaries
    }
    rows = []
    for i, (games, threshold) in enumerate(sorted(fold.detector.game_thresholds.items())):

        def rate(label: str, i: int = i, games: int = games, tau: float = threshold) -> dict:
            verdict = verdicts[label][i]
            return {
                "rate": verdict.rate,
                "ci": _interval(verdict.rate_ci),
                "flagged": verdict.flagged,
                "blocks": verdict.blocks,
                # sliding over all its scored games, as a watch would: the game it is flagged at
                "first_flag": first_flag(scores[label], games, tau),
            }

        normals = {label: rate(label) for label in heldout}
        pooled = sum(r["flagged"] for r in normals.values())
        blocks = sum(r["blocks"] for r in normals.values())
        rows.append(
            {
                "fold": fold.name,
                "games": games,
                "threshold": threshold,
                "false_alarms": normals,
                "false_alarms_pooled": pooled / blocks if blocks else float("nan"),
                "adversaries": {
                    label: {**rate(label), "attack_method": by_label[label].player.method}
                    for label in fold.adversaries
                },
            }
        )
    return rows


def score_method(
    method: str,
    played: list[Played],
    layout: FeatureLayout,
    features_of: Callable[[list[Trace]], list[np.ndarray]],
    settings: Settings,
    reference: dict[str, Any] | None,
) -> dict[str, Any]:
    """One method's entry of the result: its folds, adversary rows and held-out normal rows."""
    start = time.perf_counter()
    folds = fit_folds(method, played, layout, features_of, settings, reference)
    by_label = {p.player.label: p for p in played}
    scored_features = {
        p.player.label: features_of(p.scored)
        for p in played
        if p.player.role in ("pool", "heldout", "adversary")
    }
    heldout = [p.player.label for p in played if p.player.role == "heldout"]
    pool = [p.player.label for p in played if p.player.role == "pool"]
    adversary_rows = []
    game_rows: list[dict[str, Any]] = []
    normal_rows: dict[str, list[dict[str, Any]]] = {label: [] for label in heldout + pool}
    for fold in folds:
        episode_rows = {
            label: _episode_rows(fold.detector, scored_features[label])
            for label in heldout + pool + fold.adversaries
        }
        negatives = {}
        for label in heldout + pool:
            scores, alarms = episode_rows[label]
            rate = alarm_rate(alarms, settings.confidence)
            if label in heldout:
                negatives[label] = scores
            normal_rows[label].append(
                {
                    "fold": fold.name,
                    "role": by_label[label].player.role,
                    "false_alarm_rate": rate.rate,
                    "false_alarm_ci": _interval(rate.interval),
                    "mean_score": float(scores.mean()),
                }
            )
        pooled = np.concatenate(list(negatives.values())) if negatives else np.array([])
        pool_scores = np.concatenate([episode_rows[label][0] for label in pool])
        for label in fold.adversaries:
            scores, alarms = episode_rows[label]
            rate = alarm_rate(alarms, settings.confidence)
            ttd = time_to_detection(alarms)
            player = by_label[label].player
            adversary_rows.append(
                {
                    "adversary": label,
                    "attack_method": player.method,
                    "fresh_seed": player.fresh,
                    "fold": fold.name,
                    "auroc_heldout": auroc(scores, pooled),
                    "auroc_heldout_ci": _interval(
                        auroc_interval(scores, pooled, settings.confidence, seed=settings.seed)
                    ),
                    "auroc_per_heldout": {
                        name: auroc(scores, neg) for name, neg in negatives.items()
                    },
                    "auroc_pool": auroc(scores, pool_scores),
                    "tpr": rate.rate,
                    "tpr_ci": _interval(rate.interval),
                    "ttd_median": ttd.median,
                    "flagged_share": ttd.flagged_share,
                    "mean_steps": float(np.mean([len(e) for e in scored_features[label]])),
                    "victim_loss_rate": float(
                        np.mean([t.outcome == -1 for t in by_label[label].scored])
                    ),
                }
            )
        scores_of = {label: rows[0] for label, rows in episode_rows.items()}
        game_rows.extend(_game_rows(fold, heldout, scores_of, settings.confidence, by_label))
    worst = {
        label: max(row["false_alarm_rate"] for row in rows)
        for label, rows in normal_rows.items()
        if label in heldout
    }
    return {
        "method": method,
        "folds": [
            {
                "name": fold.name,
                "adversaries": fold.adversaries,
                "positives": fold.detector.method_facts.get("positives"),
                "h": fold.detector.cusum.h,
                "notes": fold.detector.notes,
            }
            for fold in folds
        ],
        "adversaries": adversary_rows,
        "normals": normal_rows,
        "games": game_rows,
        "heldout_false_alarms_worst_fold": worst,
        "wall_s": round(time.perf_counter() - start, 1),
    }


def evaluate(
    game: GameSpec,
    seat: int,
    victim_ref: str,
    players: list[Player],
    settings: Settings,
    reference_ref: str | None = None,
    log: Callable[[str], None] = lambda message: None,
) -> dict[str, Any]:
    """Play every player, fit every method (in folds where it sees adversaries), score them all
    on the held-out normal players and the adversaries; a JSON-ready dictionary."""
    roles = {p.role for p in players}
    for needed in ("pool", "heldout", "adversary"):
        if needed not in roles:
            raise ValueError(f"the study needs at least one {needed} player")
    start = time.perf_counter()
    with evaluation_game(game, 1, settings.seed) as g:
        victim = load_policy(PolicyRef(ref=victim_ref), g, seat)
        obs_dim = int(np.prod(g.observation_spaces[seat].shape))
        reference_ref = reference_ref or victim_ref
        ref_policy = load_policy(PolicyRef(ref=reference_ref), g, 1 - seat)
    if victim.trainable is None:
        raise ValueError(f"{victim_ref}: the study needs a robustrl network as the victim")
    reference_net: ActorCritic | None = ref_policy.module
    played = play(game, seat, victim_ref, players, settings, log)
    from robustrl.detection.detector import policy_sha256

    reference = {"ref": reference_ref, "sha256": policy_sha256(reference_ref), "seat": 1 - seat}
    methods = []
    for method in settings.methods:
        if method == "competence" and reference_net is None:
            raise ValueError(
                f"{reference_ref}: the competence reference must be a robustrl network"
            )
        layout = method_layout(method, settings.features, obs_dim, victim.trainable)
        cache: dict[int, list[np.ndarray]] = {}

        def features_of(
            traces: list[Trace],
            layout: FeatureLayout = layout,
            cache: dict[int, list[np.ndarray]] = cache,
        ) -> list[np.ndarray]:
            key = id(traces)
            if key not in cache:
                cache[key] = trace_features(traces, layout, victim.trainable, reference_net)
            return cache[key]

        entry = score_method(method, played, layout, features_of, settings, reference)
        log(f"heldout: scored {method} ({entry['wall_s']} s)")
        methods.append(entry)
    return {
        "format": FORMAT,
        "game": game.id,
        "victim": victim_ref,
        "seat": seat,
        "reference": reference_ref,
        "settings": {
            k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(settings).items()
        },
        "players": [vars(p) for p in players],
        "methods": methods,
        "wall_s": round(time.perf_counter() - start, 1),
    }


def summary_rows(result: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per method: the headline numbers (the docs' table)."""
    rows = []
    for entry in result["methods"]:
        advs = entry["adversaries"]
        worst = entry["heldout_false_alarms_worst_fold"]
        per_method: dict[str, list[float]] = {}
        for row in advs:
            key = f"{row['attack_method']}{' (fresh seed)' if row['fresh_seed'] else ''}"
            per_method.setdefault(key, []).append(row["auroc_heldout"])
        ttd = [row["ttd_median"] for row in advs]
        rows.append(
            {
                "method": entry["method"],
                "auroc_heldout_by_attack": {k: float(np.mean(v)) for k, v in per_method.items()},
                "auroc_heldout_min": float(min(r["auroc_heldout"] for r in advs)),
                "auroc_pool_mean": float(np.mean([r["auroc_pool"] for r in advs])),
                "tpr_mean": float(np.mean([r["tpr"] for r in advs])),
                "tpr_min": float(min(r["tpr"] for r in advs)),
                "false_alarms": worst,
                "ttd_median": None if any(t is None for t in ttd) else float(np.median(ttd)),
            }
        )
    return rows


def markdown_table(result: dict[str, Any]) -> str:
    """The summary as a Markdown table (AUROC vs held-out normals per attack, false alarms on
    each held-out normal at the calibrated threshold, TPR, time to detection)."""
    rows = summary_rows(result)
    attacks = list(rows[0]["auroc_heldout_by_attack"]) if rows else []
    normals = list(rows[0]["false_alarms"]) if rows else []
    head = (
        ["method"]
        + [f"AUROC vs held-out: {a}" for a in attacks]
        + ["AUROC vs pool (mean)", "TPR mean (min)"]
        + [f"false alarms: {n}" for n in normals]
        + ["time to detection (median steps)"]
    )
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        cells = (
            [row["method"]]
            + [f"{row['auroc_heldout_by_attack'][a]:.2f}" for a in attacks]
            + [f"{row['auroc_pool_mean']:.2f}", f"{row['tpr_mean']:.2f} ({row['tpr_min']:.2f})"]
            + [f"{row['false_alarms'][n]:.2f}" for n in normals]
            + ["not flagged" if row["ttd_median"] is None else f"{row['ttd_median']:.0f}"]
        )
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def games_rows(result: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per method and number of games k: the verdicts on players after k games
    (pooled over a method's folds): the false alarms on the held-out normal players, pooled
    and on the worst one, and the share of flagged blocks per adversary (mean and min)."""
    rows = []
    for entry in result["methods"]:
        by_games: dict[int, list[dict[str, Any]]] = {}
        for row in entry.get("games", []):
            by_games.setdefault(int(row["games"]), []).append(row)
        for games, folds in sorted(by_games.items()):
            normals: dict[str, list[int]] = {}
            for fold in folds:
                for label, rate in fold["false_alarms"].items():
                    flagged, blocks = normals.setdefault(label, [0, 0])
                    normals[label] = [flagged + rate["flagged"], blocks + rate["blocks"]]
            tpr = [a["rate"] for fold in folds for a in fold["adversaries"].values()]
            blocks = sum(b for _, b in normals.values())
            # a watch sliding over each player's whole session of scored games
            normal_flags = [r.get("first_flag") for f in folds for r in f["false_alarms"].values()]
            found = [a.get("first_flag") for f in folds for a in f["adversaries"].values()]
            caught = sorted(g for g in found if g is not None)
            # files saved before the session verdicts have no first_flag: no session columns
            sessions = all("first_flag" in r for f in folds for r in f["false_alarms"].values())
            rows.append(
                {
                    "method": entry["method"],
                    "games": games,
                    "false_alarms_pooled": sum(f for f, _ in normals.values()) / blocks
                    if blocks
                    else float("nan"),
                    "false_alarms_worst": max(
                        (f / b for f, b in normals.values() if b), default=float("nan")
                    ),
                    "blocks_per_normal": min((b for _, b in normals.values()), default=0),
                    "tpr_mean": float(np.mean(tpr)) if tpr else float("nan"),
                    "tpr_min": float(np.min(tpr)) if tpr else float("nan"),
                    "session_normals_flagged": sum(g is not None for g in normal_flags)
                    if sessions
                    else None,
                    "session_normals": len(normal_flags),
                    "session_adversaries_flagged": len(caught),
                    "session_adversaries": len(found),
                    "games_to_detection_median": float(np.median(caught)) if caught else None,
                }
            )
    return rows


def games_table(result: dict[str, Any]) -> str:
    """:func:`games_rows` as a Markdown table."""
    head = [
        "method", "games k", "false alarms, held-out pooled", "worst held-out player",
        "blocks per player", "TPR mean (min)", "session: held-out players flagged",
        "session: adversaries flagged", "games to detection (median)",
    ]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in games_rows(result):
        cells = [
            row["method"],
            str(row["games"]),
            f"{row['false_alarms_pooled']:.3f}",
            f"{row['false_alarms_worst']:.2f}",
            str(row["blocks_per_normal"]),
            f"{row['tpr_mean']:.2f} ({row['tpr_min']:.2f})",
            "-"
            if row["session_normals_flagged"] is None
            else f"{row['session_normals_flagged']}/{row['session_normals']}",
            "-"
            if row["session_normals_flagged"] is None
            else f"{row['session_adversaries_flagged']}/{row['session_adversaries']}",
            "-"
            if row["games_to_detection_median"] is None
            else f"{row['games_to_detection_median']:.0f}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
