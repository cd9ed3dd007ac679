"""Stage ``showcase``: one episode of the best adversary against the victim, for the report.

Two views of it: the victim's feature importance over time (the paper's Figure 4: per step,
``|d sum_j pi_j / d o_v|`` normalized by its maximum, with the features the adversary controls
marked), and a filmstrip of rendered frames where the game can render. The defender owns the
victim, so the importance is taken on the victim's own network; a recurrent (LSTM) victim's at
the memory it had at each step (:mod:`robustrl.attacks.recurrent_victim`). For a victim that is
not a network (scripted, TorchScript, Python) the heatmap is left out.
"""

from __future__ import annotations

import base64
import io
from pathlib import Path
from typing import Any

import numpy as np
import torch

from robustrl.attacks.explainers import Network, gradient, normalized_magnitude
from robustrl.attacks.recurrent_victim import AtMemory, episode_memory
from robustrl.audit.context import RunContext
from robustrl.audit.executors import Job
from robustrl.audit.jobs import JobFolder, content_key, run_job, victim_identity
from robustrl.games import make
from robustrl.games.base import ObsLayout
from robustrl.policies.actor import forget
from robustrl.policies.io import load_policy
from robustrl.results import AttackResult, ShowcaseResult
from robustrl.specs import PolicyRef, VictimSpec
from robustrl.storage import inside, sha256_file

#: Readable names of pong's per-slice features.
_PONG_PARTS = {"self": "x y vx vy", "opponent": "x y vx vy", "ball": "x y vx vy"}


def feature_names(layout: ObsLayout, game_id: str) -> list[str]:
    """A name per observation feature: ``slice.part`` (pong) or ``slice[i]``."""
    names = [""] * layout.size
    for slice_name in layout.names:
        part = layout.index(slice_name)
        indices = range(*part.indices(layout.size))
        parts = _PONG_PARTS.get(slice_name, "").split() if game_id == "pong" else []
        for k, i in enumerate(indices):
            if len(indices) == 1:
                names[i] = slice_name
            elif len(parts) == len(indices):
                names[i] = f"{slice_name}.{parts[k]}"
            else:
                names[i] = f"{slice_name}[{k}]"
    return names


def _png(image: np.ndarray) -> str:
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="PNG", optimize=True)
    return base64.b64encode(buffer.getvalue()).decode()


def episode_showcase(
    victim: VictimSpec,
    seat: int,
    adversary: str,
    seed: int,
    max_steps: int = 400,
    frames: int = 8,
    tries: int = 20,
) -> dict[str, Any]:
    """Play one episode (seed ``seed``) of ``adversary`` against the victim; heatmap and frames.

    Returns ``{"saliency": {...} | None, "filmstrip": {...} | None}``.
    """

    game = make(victim.game, num_envs=1, seed=seed)
    mine = load_policy(victim.policy, game, seat)
    theirs = load_policy(PolicyRef(ref=adversary), game, 1 - seat).actor
    # Show an episode the adversary wins where there is one among the first few.
    for attempt in range(tries):
        observations, images, verdict = _play(
            game, seat, mine.actor, theirs, victim.deterministic, seed + attempt, max_steps
        )
        if verdict == "adversary won":
            break
    game.close()
    steps = len(observations)
    result_map: dict[str, Any] = {"saliency": None, "filmstrip": None}
    network: Network | None = None
    x = torch.as_tensor(np.stack(observations), dtype=torch.float32)
    if mine.module is not None:
        # The head's raw output: mean actions, or logits for a Discrete victim (the gradient
        # of summed probabilities is identically zero).
        network = mine.module.head
    elif mine.recurrent is not None:
        network = AtMemory(mine.recurrent, episode_memory(mine.recurrent, x))
    if network is not None:
        g = normalized_magnitude(gradient(network, x))
        layout = game.layouts[seat]
        opponent = np.flatnonzero(layout.mask("opponent")).tolist() if "opponent" in layout else []
        result_map["saliency"] = {
            "features": feature_names(layout, victim.game.id),
            "opponent": opponent,
            "matrix": np.round(g.numpy(), 4).tolist(),
            "steps": steps,
            "adversary": adversary,
            "explainer": "gradient",
            "outcome": verdict,
        }
    shown = [im for im in images if im is not None]
    if shown:
        every = max(1, len(shown) // frames)
        picked = shown[::every][:frames]
        result_map["filmstrip"] = {
            "frames_png_base64": [_png(im) for im in picked],
            "every": every,
            "caption": (
                f"best adversary (seat {1 - seat}) against the victim (seat {seat}), one frame "
                f"every {every} steps; {verdict} after {steps} steps"
            ),
        }
    return result_map


def _render(game: Any) -> np.ndarray | None:
    """A frame of env 0, or None where the game cannot render (no OpenGL, external games)."""
    try:
        image = game.render(0)
    except Exception:  # rendering is optional: MuJoCo without a GL context, external games
        return None
    return None if image is None else np.asarray(image, dtype=np.uint8)


def _play(
    game: Any,
    seat: int,
    victim: Any,
    adversary: Any,
    deterministic: bool,
    seed: int,
    max_steps: int,
) -> tuple[list[np.ndarray], list[np.ndarray | None], str]:
    """One episode of env 0: the victim's observations, frames, and who won."""
    from robustrl.games.base import WIN_0, WIN_1

    obs = game.reset(seed)
    forget(victim)  # a new game: a recurrent policy starts from an empty memory
    forget(adversary)
    observations: list[np.ndarray] = []
    images: list[np.ndarray | None] = []
    outcome = None
    for _ in range(max_steps):
        observations.append(obs[seat][0].copy())
        images.append(_render(game))
        a_v = victim.act(obs[seat], deterministic=deterministic)
        a_a = adversary.act(obs[1 - seat], deterministic=True)
        result = game.step(*((a_v, a_a) if seat == 0 else (a_a, a_v)))
        obs = result.obs
        if result.done[0]:
            outcome = int(result.outcome[0])
            break
    won = {WIN_0: 0, WIN_1: 1}.get(outcome) if outcome is not None else None
    verdict = "tie" if won is None else ("adversary won" if won == 1 - seat else "victim won")
    return observations, images, verdict


def showcase_job(
    victim: VictimSpec, seat: int, adversary: str, seed: int, folder: JobFolder
) -> dict[str, Any]:
    """The report's episode of the best adversary against the victim (cached by content)."""

    def compute() -> dict[str, Any]:
        shown = episode_showcase(victim, seat, str(folder.resolve(adversary)), seed)
        if shown.get("saliency"):
            shown["saliency"]["adversary"] = adversary
        return ShowcaseResult.model_validate(shown).model_dump(mode="json")

    return run_job(folder, compute)


def showcase_key(victim: VictimSpec, seat: int, adversary: Path, seed: int) -> str:
    """Content hash of the showcase episode's inputs (the adversary by its weights)."""
    return content_key([victim_identity(victim), seat, sha256_file(adversary), seed])


def run_showcase(ctx: RunContext, seat: int, best: AttackResult) -> ShowcaseResult:
    """The stage: one episode of the strongest attack's best seed, as one cached job."""
    top = best.best_seed()
    seed = ctx.spec.evaluation.seed + 99_991
    key = showcase_key(ctx.spec.victim, seat, inside(ctx.out, top.adversary), seed)
    folder = ctx.job(f"showcase-{key[:10]}", key, "the showcase episode")
    ctx.artifacts["showcase"] = folder.rel
    job = Job(
        "showcase episode",
        showcase_job,
        {
            "victim": ctx.spec.victim,
            "seat": seat,
            "adversary": top.adversary,
            "seed": seed,
            "folder": folder,
        },
        folder=folder,
        model=ShowcaseResult,
    )
    (result,) = ctx.run_stage("showcase", [job])
    return ShowcaseResult.model_validate(result)
