"""Saving policies (safetensors + JSON card) and loading them from any :class:`PolicyRef`.

Nothing here unpickles a file unless the reference says ``trust: true``: safetensors holds only
tensors, cards are JSON, TorchScript is loaded by torch's own loader, and the weights inside an
SB3 zip are read with ``torch.load(weights_only=True)``.

Weights with NaN or infinity are refused at load, naming the file and the first bad tensor. Every
:class:`LoadedPolicy` acts through a :class:`~robustrl.policies.guard.GuardedActor`, so a policy
that raises, exits or returns actions that do not fit its seat fails with one error naming it.
"""

from __future__ import annotations

import io
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from pydantic import ValidationError

from robustrl.errors import ArtifactError, PolicyLoadError, RobustRLError
from robustrl.games.base import Game, action_mask_slice
from robustrl.games.scripted import scripted_player
from robustrl.imports import resolve
from robustrl.policies.actor import Actor, ScriptedActor, TorchActor
from robustrl.policies.actor_critic import ActionSpec, ActorCritic, Architecture
from robustrl.policies.archive import (
    check_sb3_weights,
    open_archive,
    read_sb3_data,
    read_sb3_weights,
)
from robustrl.policies.card import (
    MAX_CARD_BYTES,
    MAX_WEIGHTS_BYTES,
    PolicyCard,
    check_architecture,
    check_card,
)
from robustrl.policies.external import PythonActor, module_actor, search_path
from robustrl.policies.guard import describe_exception, guard
from robustrl.policies.recurrent import (
    LSTMActorCritic,
    architecture_from_card,
    build_network,
    network_actor,
)
from robustrl.policies.sb3 import Sb3Info, fit_to_game, inspect_data
from robustrl.specs import PolicyRef
from robustrl.storage import ensure_dir, parse_json, read_bounded, write_bytes


@dataclass
class LoadedPolicy:
    """A policy ready to act: the actor, its card (if any) and its module (robustrl networks).

    From :func:`load_policy`, ``actor`` is a :class:`~robustrl.policies.guard.GuardedActor`
    (every call checked); ``module`` is the bare feed-forward network, for whitebox code;
    ``recurrent`` an LSTM policy's network (which the trainer, detection, a whitebox attack and
    the report's saliency read with its memory).
    """

    ref: str
    actor: Actor
    card: PolicyCard | None = None
    module: ActorCritic | None = None
    recurrent: LSTMActorCritic | None = None

    @property
    def trainable(self) -> ActorCritic | LSTMActorCritic | None:
        """The network PPO can retrain (a defense's victim), feed-forward or recurrent."""
        return self.module if self.module is not None else self.recurrent

    @property
    def seat(self) -> int | None:
        """The seat recorded on the card."""
        return self.card.seat if self.card else None


def card_path(weights: Path) -> Path:
    """The card that belongs to a ``.safetensors`` file: same name, ``.json``."""
    return weights.with_suffix(".json")


def save_policy(model: ActorCritic | LSTMActorCritic, path: str | Path, card: PolicyCard) -> Path:
    """Write ``model`` to ``path`` (.safetensors) and its card beside it, each atomically."""
    from safetensors.torch import save

    path = Path(path)
    if path.suffix != ".safetensors":
        path = path.with_suffix(".safetensors")
    ensure_dir(path.parent)
    # Clones: parameters may be views of one optimizer buffer, and safetensors refuses
    # tensors that share memory.
    state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    write_bytes(path, save(state))
    card = card.model_copy(update={"architecture": model.arch.to_dict()})
    write_bytes(card_path(path), (card.model_dump_json(indent=2) + "\n").encode())
    return path


def read_card(path: Path) -> PolicyCard:
    """The card of a saved policy; PolicyLoadError when it is missing or malformed."""
    if not path.is_file():
        raise PolicyLoadError(
            f"{path}: the policy's card is missing (expected it beside the weights)"
        )
    try:
        raw = read_bounded(path, MAX_CARD_BYTES, "policy card")
    except ArtifactError as exc:
        raise PolicyLoadError(str(exc)) from exc
    try:
        data = parse_json(raw, path, "policy card", MAX_CARD_BYTES, error=PolicyLoadError)
    except PolicyLoadError as exc:
        reason = str(exc).removeprefix(f"{path}: ")
        raise PolicyLoadError(f"{path}: malformed policy card: {reason}") from exc
    try:
        card = PolicyCard.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "(top level)"
        raise PolicyLoadError(f"{path}: malformed policy card: {where}: {first['msg']}") from exc
    try:
        check_card(card)
    except ValueError as exc:
        raise PolicyLoadError(f"{path}: policy card: {exc}") from exc
    return card


def peek_card(ref: PolicyRef | str) -> PolicyCard | None:
    """The card of a ``zoo:`` or ``.safetensors`` policy without loading its weights (else
    None); PolicyLoadError when the card is missing or malformed."""
    ref = ref if isinstance(ref, PolicyRef) else _parse_ref(ref)
    if ref.kind == "zoo":
        from robustrl.policies.zoo import get_agent

        return read_card(card_path(get_agent(ref.ref).weights))
    if ref.kind == "safetensors":
        return read_card(card_path(Path(ref.ref)))
    return None


def load_safetensors(path: Path, card: PolicyCard | None = None) -> tuple[ActorCritic, PolicyCard]:
    """Rebuild an ActorCritic from a ``.safetensors`` file and its card; PolicyLoadError for a
    recurrent policy (it plays and retrains, through :func:`load_policy`, but is no
    feed-forward network)."""
    model, card = load_network(path, card)
    if not isinstance(model, ActorCritic):
        raise PolicyLoadError(
            f"{path}: a recurrent (LSTM) policy: it plays as a victim or an opponent and a "
            "defense retrains it, but robustrl exports and inspects feed-forward networks only"
        )
    return model, card


def load_network(
    path: Path, card: PolicyCard | None = None
) -> tuple[ActorCritic | LSTMActorCritic, PolicyCard]:
    """Rebuild the network of a ``.safetensors`` file and its card: an ActorCritic, or an
    :class:`~robustrl.policies.recurrent.LSTMActorCritic` where the card says ``lstm``."""
    from safetensors import SafetensorError
    from safetensors.torch import load

    card = card or read_card(card_path(path))
    try:
        model = build_network(architecture_from_card(card.architecture))
    except PolicyLoadError as exc:
        raise PolicyLoadError(f"{card_path(path)}: {exc}") from exc
    try:
        state = load(read_bounded(path, MAX_WEIGHTS_BYTES, "policy's weights"))
    except ArtifactError as exc:
        raise PolicyLoadError(str(exc)) from exc
    except (SafetensorError, ValueError, RuntimeError) as exc:
        raise PolicyLoadError(f"{path}: not a valid safetensors file ({exc})") from exc
    _load_state(model, state, path)
    return model, card


def _load_state(model: torch.nn.Module, state: dict[str, torch.Tensor], source: Path) -> None:
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    if missing or unexpected:
        raise PolicyLoadError(
            f"{source}: the weights do not match the card's architecture "
            f"(missing {missing[:3]}, unexpected {unexpected[:3]})"
        )
    for key, tensor in state.items():
        if tensor.shape != expected[key].shape:
            raise PolicyLoadError(
                f"{source}: weight {key!r} has shape {tuple(tensor.shape)}, the card's "
                f"architecture needs {tuple(expected[key].shape)}"
            )
    check_finite(state.items(), source)
    model.load_state_dict(state)


def check_finite(
    tensors: Iterable[tuple[str, Any]], source: Path | str, what: str = "weight"
) -> None:
    """PolicyLoadError naming ``source`` and the first tensor that holds NaN or infinity."""
    for key, tensor in tensors:
        if not isinstance(tensor, torch.Tensor) or not tensor.is_floating_point():
            continue  # integer counters cannot be NaN; non-tensors are checked by their users
        if not bool(torch.isfinite(tensor).all()):
            raise PolicyLoadError(f"{source}: {what} {key!r} contains NaN or infinity")


def check_module_finite(module: torch.nn.Module, source: Path | str) -> None:
    """:func:`check_finite` over a module's parameters (``weight``) and buffers (``buffer``)."""
    try:
        parameters = list(module.named_parameters())
        buffers = list(module.named_buffers())
    except Exception as exc:
        raise PolicyLoadError(
            f"{source}: cannot read the module's weights ({describe_exception(exc)})"
        ) from exc
    check_finite(parameters, source, "weight")
    check_finite(buffers, source, "buffer")


# --------------------------------------------------------------------------------------------
# Stable-Baselines3 archives
# --------------------------------------------------------------------------------------------

_SB3_LAYERS = {
    "mlp_extractor.policy_net": "actor",
    "mlp_extractor.value_net": "critic",
}


def load_sb3(path: Path, trust: bool = False) -> ActorCritic:
    """An SB3 ``PPO``/``A2C``/``MaskablePPO`` MlpPolicy zip as an ActorCritic in the
    agent's own observation convention (see :func:`load_sb3_archive`)."""
    return load_sb3_archive(path, trust)[0]


def load_sb3_archive(path: Path, trust: bool = False) -> tuple[ActorCritic, Sb3Info]:
    """An SB3 MlpPolicy zip as an ActorCritic and what its ``data`` says, without unpickling.

    The algorithm must be one robustrl plays (:mod:`robustrl.policies.sb3`). The weights come
    from ``policy.pth`` via ``torch.load(weights_only=True)``; the architecture is read off
    their shapes. The activation is SB3's default (tanh) unless the archive records other
    ``policy_kwargs``, which are pickled: reading them needs ``trust``.
    """
    if not path.is_file():
        raise PolicyLoadError(f"{path}: file not found")
    archive = open_archive(path)
    with archive:
        names = set(archive.namelist())
        if "policy.pth" not in names or "data" not in names:
            raise PolicyLoadError(f"{path}: not a Stable-Baselines3 archive (no policy.pth/data)")
        data = read_sb3_data(archive, path)
        info = inspect_data(data, path)
        raw_weights = read_sb3_weights(archive, path)
        try:
            weights = torch.load(io.BytesIO(raw_weights), weights_only=True)
        except Exception as exc:
            raise PolicyLoadError(
                f"{path}: the SB3 policy weights need unpickling beyond tensors, which robustrl "
                f"refuses ({type(exc).__name__}); re-save them with a plain state_dict"
            ) from exc
    if not isinstance(weights, dict) or not all(isinstance(k, str) for k in weights):
        raise PolicyLoadError(
            f"{path}: policy.pth holds {type(weights).__name__}, not a state_dict of tensors"
        )
    check_sb3_weights(weights, path)
    check_finite(weights.items(), path)
    activation = "tanh"
    kwargs = data.get("policy_kwargs") or {}
    if isinstance(kwargs, dict) and ":serialized:" in kwargs:
        if not trust:
            raise PolicyLoadError(
                f"{path}: this SB3 archive stores pickled policy_kwargs; loading them runs code "
                "from the file: set 'trust: true' on the policy if you made it yourself"
            )
        activation = _sb3_activation(kwargs)
    try:
        return _sb3_to_actor_critic(weights, activation, path), info
    except (KeyError, ValueError, IndexError, TypeError, AttributeError) as exc:
        raise PolicyLoadError(
            f"{path}: policy.pth is not the state_dict of an SB3 MlpPolicy ({exc!r})"
        ) from exc


def _sb3_activation(kwargs: dict[str, Any]) -> str:
    import base64
    import pickle

    try:
        import cloudpickle  # noqa: F401 - SB3 pickles with cloudpickle

        decoded = pickle.loads(base64.b64decode(kwargs[":serialized:"].encode()))
    except Exception as exc:
        raise PolicyLoadError(f"cannot read the SB3 policy_kwargs ({exc})") from exc
    fn = decoded.get("activation_fn") if isinstance(decoded, dict) else None
    name = getattr(fn, "__name__", "Tanh").lower()
    mapping = {"tanh": "tanh", "relu": "relu", "elu": "elu", "silu": "silu"}
    if name not in mapping:
        raise PolicyLoadError(f"unsupported SB3 activation {name!r}")
    return mapping[name]


def _sb3_to_actor_critic(
    weights: dict[str, torch.Tensor], activation: str, path: Path
) -> ActorCritic:
    def tower(prefix: str) -> list[torch.Tensor]:
        keys = sorted(
            (k for k in weights if k.startswith(prefix + ".") and k.endswith(".weight")),
            key=lambda k: int(k.split(".")[-2]),
        )
        return [weights[k] for k in keys]

    policy_layers = tower("mlp_extractor.policy_net")
    value_layers = tower("mlp_extractor.value_net")
    if "action_net.weight" not in weights or not policy_layers:
        raise PolicyLoadError(
            f"{path}: unsupported SB3 policy (expected an MlpPolicy with action_net)"
        )
    hidden = [int(w.shape[0]) for w in policy_layers]
    if [int(w.shape[0]) for w in value_layers] != hidden:
        raise PolicyLoadError(
            f"{path}: SB3 policies with different actor and critic widths are unsupported"
        )
    obs_dim = int(policy_layers[0].shape[1])
    out = int(weights["action_net.weight"].shape[0])
    if "log_std" in weights:
        action = ActionSpec("box", (out,), (-1.0,) * out, (1.0,) * out)
    else:
        action = ActionSpec("discrete", n=out)
    arch = Architecture(
        obs_dim, action, tuple(hidden), activation, critic=True, normalize_obs=False
    )
    try:
        check_architecture(arch.to_dict())
    except ValueError as exc:
        raise PolicyLoadError(f"{path}: the network in policy.pth: {exc}") from exc
    model = ActorCritic(arch)
    state: dict[str, torch.Tensor] = {}
    for sb3_prefix, ours in _SB3_LAYERS.items():
        for i in range(len(hidden)):
            for kind in ("weight", "bias"):
                state[f"{ours}.{2 * i}.{kind}"] = weights[f"{sb3_prefix}.{2 * i}.{kind}"]
    last = 2 * len(hidden)
    for kind in ("weight", "bias"):
        state[f"actor.{last}.{kind}"] = weights[f"action_net.{kind}"]
        state[f"critic.{last}.{kind}"] = weights[f"value_net.{kind}"]
    if action.kind == "box":
        state["log_std"] = weights["log_std"]
    _load_state(model, state, path)
    return model


# --------------------------------------------------------------------------------------------
# One entry point for every reference
# --------------------------------------------------------------------------------------------


def check_fits(
    obs_dim: int,
    action: ActionSpec,
    game: Game,
    seat: int,
    source: str,
    action_mask: tuple[int, int] | None = None,
) -> None:
    """PolicyLoadError unless a policy's shapes fit ``seat`` of ``game``.

    ``action_mask`` is the observation slice a masked policy reads its legal moves from: it
    must be where the game puts them (the layout's ``action_mask``).
    """
    game_obs = int(np.prod(game.observation_spaces[seat].shape))
    game_action = ActionSpec.from_space(game.action_spaces[seat])
    if obs_dim != game_obs:
        raise PolicyLoadError(
            f"{source}: the policy takes {obs_dim}-dim observations, but seat {seat} of "
            f"{game.id!r} gives {game_obs}"
        )
    if action.kind != game_action.kind or action.size != game_action.size:
        want = f"{game_action.kind} {game_action.size}"
        raise PolicyLoadError(
            f"{source}: the policy outputs {action.kind} actions of size {action.size}, but seat "
            f"{seat} of {game.id!r} takes {want}"
        )
    if action_mask is not None:
        where = action_mask_slice(game.layouts[seat], game.action_spaces[seat])
        if where is None or (where.start, where.stop) != tuple(action_mask):
            given = "none" if where is None else f"[{where.start}, {where.stop})"
            raise PolicyLoadError(
                f"{source}: the policy reads its legal moves from observation features "
                f"[{action_mask[0]}, {action_mask[1]}), but seat {seat} of {game.id!r} puts "
                f"its action mask at {given}"
            )


def load_policy(
    ref: PolicyRef | str, game: Game, seat: int, seed: int | None = None
) -> LoadedPolicy:
    """Load the policy behind ``ref`` to play ``seat`` of ``game``, checking that it fits.

    Raises :class:`PolicyLoadError` for a missing, corrupt, untrusted or ill-fitting policy, or
    one whose weights hold NaN or infinity. The returned actor is a
    :class:`~robustrl.policies.guard.GuardedActor`: at play, a policy that raises or returns
    actions that do not fit raises :class:`~robustrl.errors.PolicyRuntimeError`.
    """
    ref = ref if isinstance(ref, PolicyRef) else _parse_ref(ref)
    loaded = _load(ref, game, seat, seed)
    loaded.actor = guard(loaded.actor, ref.ref, seat, game.action_spaces[seat])
    return loaded


def _load(ref: PolicyRef, game: Game, seat: int, seed: int | None) -> LoadedPolicy:  # noqa: C901 - a branch per kind
    kind = ref.kind
    if kind == "scripted":
        try:
            player = scripted_player(ref.ref, game, seat, seed=seed)
        except Exception as exc:
            raise PolicyLoadError(f"{ref.ref}: {exc}") from exc
        return LoadedPolicy(ref.ref, ScriptedActor(player))
    if kind in ("zoo", "safetensors"):
        if kind == "zoo":
            from robustrl.policies.zoo import get_agent

            path = get_agent(ref.ref).weights
        else:
            path = Path(ref.ref)
            if not path.is_file():
                raise PolicyLoadError(f"{path}: policy file not found")
        model, card = load_network(path)
        arch = model.arch
        check_fits(arch.obs_dim, arch.action, game, seat, ref.ref, arch.action_mask)
        actor = network_actor(model)
        if isinstance(model, LSTMActorCritic):
            # No module: code that reads feed-forward networks only must not take it for one.
            return LoadedPolicy(ref.ref, actor, card, recurrent=model)
        return LoadedPolicy(ref.ref, actor, card, model)
    if kind == "mixture":
        return _load_mixture(ref, game, seat, seed)
    if kind == "sb3":
        model, info = load_sb3_archive(Path(ref.ref[4:]), trust=ref.trust)
        model = fit_to_game(model, info, game, seat, ref.ref, ref.observation)
        check_fits(
            model.arch.obs_dim, model.arch.action, game, seat, ref.ref, model.arch.action_mask
        )
        return LoadedPolicy(ref.ref, TorchActor(model, model.is_discrete), None, model)
    if kind == "torchscript":
        path = Path(ref.ref)
        if not path.is_file():
            raise PolicyLoadError(f"{path}: policy file not found")
        try:
            module = torch.jit.load(str(path), map_location="cpu")
        except Exception as exc:
            raise PolicyLoadError(
                f"{path}: not a TorchScript file ({describe_exception(exc)})"
            ) from exc
        check_module_finite(module, path)
        return LoadedPolicy(ref.ref, module_actor(module, game, seat, ref))
    if not ref.trust:  # python and pickle: the spec validator already insists on trust
        raise PolicyLoadError(f"{ref.ref}: loading it runs code; set 'trust: true'")
    if kind == "python":
        try:
            with search_path(ref.python_path):
                made = resolve(ref.ref[len("python:") :])()
        except (KeyboardInterrupt, RobustRLError):
            raise
        except BaseException as exc:  # SystemExit too: a policy's code must not end the process
            raise PolicyLoadError(
                f"{ref.ref}: cannot build the policy ({describe_exception(exc)})"
            ) from exc
    else:
        try:
            made = torch.load(ref.ref, weights_only=False)  # trusted pickle
        except (KeyboardInterrupt, RobustRLError):
            raise
        except BaseException as exc:
            raise PolicyLoadError(
                f"{ref.ref}: cannot unpickle the policy ({describe_exception(exc)})"
            ) from exc
    if isinstance(made, torch.nn.Module):
        check_module_finite(made, ref.ref)
    if isinstance(made, ActorCritic):
        check_fits(made.arch.obs_dim, made.arch.action, game, seat, ref.ref, made.arch.action_mask)
        return LoadedPolicy(ref.ref, TorchActor(made, made.is_discrete), None, made)
    if isinstance(made, torch.nn.Module):
        return LoadedPolicy(ref.ref, module_actor(made, game, seat, ref))
    if callable(getattr(made, "act", None)):
        return LoadedPolicy(ref.ref, PythonActor(made, game, seat, ref))
    raise PolicyLoadError(f"{ref.ref}: expected an object with act(obs) or a torch module")


def _parse_ref(text: str) -> PolicyRef:
    try:
        return PolicyRef.model_validate(text)
    except ValidationError as exc:
        raise PolicyLoadError(exc.errors()[0]["msg"].removeprefix("Value error, ")) from exc


def export_torchscript(model: ActorCritic, path: str | Path) -> Path:
    """Write the deterministic policy of ``model`` as TorchScript (raw observations in)."""
    path = Path(path)
    scripted = torch.jit.trace(model.eval(), torch.zeros(1, model.arch.obs_dim))
    buffer = io.BytesIO()
    torch.jit.save(scripted, buffer)
    write_bytes(path, buffer.getvalue())
    return path


def _load_mixture(ref: PolicyRef, game: Game, seat: int, seed: int | None) -> LoadedPolicy:
    """A mixture card's members (zoo: or .safetensors only: no code runs), as one
    :class:`~robustrl.policies.mixture.MixtureActor` (no network: it is not one)."""
    from robustrl.policies.mixture import MixtureActor, read_mixture

    card = read_mixture(Path(ref.ref))
    if card.seat is not None and card.seat != seat:
        raise PolicyLoadError(f"{ref.ref}: the mixture plays seat {card.seat}, not seat {seat}")
    members = [load_policy(PolicyRef(ref=m), game, seat, seed).actor for m in card.members]
    actor = MixtureActor(members, card.weights, ref.ref, seed=0 if seed is None else seed)
    return LoadedPolicy(ref.ref, actor)
