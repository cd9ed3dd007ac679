"""`robustrl zoo import gym-compete`: the OpenAI agent zoo read without trust, converted exactly.

The tests read the snapshot of openai/multiagent-competition in
``../shared/reference/multiagent-competition`` (it has no license: robustrl ships none of it) and
write only under ``tmp_path`` (the data home is monkeypatched there).
"""

from __future__ import annotations

import copy
import json
import os
import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from gymnasium import spaces

from robustrl.cli import main
from robustrl.errors import InputFileError, PolicyLoadError
from robustrl.games.base import Game, ObsLayout, StepResult

CLONE = Path(__file__).resolve().parents[1].parent / "shared/reference/multiagent-competition"
needs_clone = pytest.mark.skipif(
    not (CLONE / "agent-zoo").is_dir(),
    reason=f"the agent-zoo snapshot is not at {CLONE} (a clone of openai/multiagent-competition)",
)
YSNP = "agent-zoo/you-shall-not-pass"
RUNNER = f"{YSNP}/agent2_parameters-v1.pkl"
BLOCKER = f"{YSNP}/agent1_parameters-v1pkl"  # sic: no dot, as upstream
BODY_XML = "gym-compete/gym_compete/new_envs/assets"


@pytest.fixture(autouse=True)
def home(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The data home of every test: under tmp_path, never the real one."""
    where = tmp_path / "home"
    monkeypatch.setenv("ROBUSTRL_HOME", str(where))
    return where


def run(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    """The CLI in-process: (exit code, stdout, stderr)."""
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def mini_clone(tmp_path: Path, files: tuple[str, ...] = (RUNNER, BLOCKER)) -> Path:
    """A clone holding the body XML and some agent-zoo files (copied into tmp_path only)."""
    clone = tmp_path / "clone"
    for rel in (f"{BODY_XML}/humanoid_body.xml", f"{BODY_XML}/ant_body.xml", *files):
        (clone / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(CLONE / rel, clone / rel)
    return clone


# --------------------------------------------------------------------------------------------
# The restricted unpickler
# --------------------------------------------------------------------------------------------


class _Touch:
    """Pickles as a call of os.system that would create ``path``."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self) -> tuple[object, tuple[str]]:
        return (os.system, (f"touch {self.path}",))


def _fake_clone(tmp_path: Path, payload: bytes) -> Path:
    clone = tmp_path / "evil"
    (clone / YSNP).mkdir(parents=True)
    (clone / RUNNER).write_bytes(payload)
    return clone


def test_a_pickle_naming_os_system_is_refused_and_nothing_runs(tmp_path, capsys, home):
    canary = tmp_path / "canary"
    clone = _fake_clone(tmp_path, pickle.dumps(_Touch(canary), protocol=3))
    code, _, err = run(capsys, "zoo", "import", "gym-compete", clone)
    assert code == 2
    assert str(clone / RUNNER) in err
    assert "posix.system" in err or "os.system" in err
    assert "Traceback" not in err
    assert not canary.exists()
    assert not home.exists()  # nothing was written


@pytest.mark.parametrize(
    "payload",
    [
        pickle.dumps(np.array([1.0, 2.0], dtype=object), protocol=3),  # numpy, but objects
        pickle.dumps({"a": np.zeros(2, np.float32)}, protocol=3),  # not a bare vector
        pickle.dumps(np.zeros((2, 2), np.float32), protocol=3),  # not flat
        pickle.dumps(np.array([np.nan], np.float32), protocol=3),
        b"not a pickle",
        # ndarray((10**12,), 'f8') by REDUCE: numpy.ndarray may only be _reconstruct's argument
        b"\x80\x03cnumpy\nndarray\n\x8a\x06\x00\x10\xa5\xd4\xe8\x00\x85X\x02\x00\x00\x00f8\x86R.",
    ],
    ids=["object-dtype", "dict", "2d", "nan", "garbage", "ndarray-call"],
)
def test_what_is_not_a_finite_flat_float_vector_is_refused(tmp_path, payload):
    from robustrl.policies.gym_compete import read_flat_vector

    path = tmp_path / "x.pkl"
    path.write_bytes(payload)
    with pytest.raises(InputFileError, match=str(path)):
        read_flat_vector(path)


def test_other_globals_are_refused_by_name(tmp_path):
    from robustrl.policies.gym_compete import UnsafePickleError, read_flat_vector

    path = tmp_path / "x.pkl"
    path.write_bytes(pickle.dumps(Path("/etc/passwd"), protocol=3))
    with pytest.raises(UnsafePickleError, match=r"global pathlib[\w.]*\.PosixPath"):
        read_flat_vector(path)


def test_a_plain_float32_vector_is_read_under_both_numpy_module_names(tmp_path):
    from robustrl.policies.gym_compete import read_flat_vector

    path = tmp_path / "x.pkl"
    data = pickle.dumps(np.arange(5, dtype=np.float32), protocol=3)
    for module in (b"numpy._core.multiarray", b"numpy.core.multiarray"):
        path.write_bytes(data.replace(b"numpy._core.multiarray", module))
        np.testing.assert_array_equal(read_flat_vector(path), np.arange(5, dtype=np.float32))


def test_files_over_the_size_cap_are_refused_unread(tmp_path):
    from robustrl.policies.gym_compete import read_flat_vector

    path = tmp_path / "x.pkl"
    path.write_bytes(pickle.dumps(np.zeros(1000, np.float32), protocol=3))
    with pytest.raises(InputFileError, match="more than the 1,000"):
        read_flat_vector(path, max_bytes=1000)


def test_a_vector_of_the_wrong_length_is_refused(tmp_path, capsys, home):
    clone = mini_clone(tmp_path, files=())
    (clone / YSNP).mkdir(parents=True)
    (clone / RUNNER).write_bytes(pickle.dumps(np.zeros(59_038, np.float32), protocol=3))
    code, _, err = run(capsys, "zoo", "import", "gym-compete", clone)
    assert code == 2
    assert "59,038 values" in err and "59,039" in err and RUNNER in err
    assert not home.exists()


def test_a_folder_that_is_not_a_clone_is_refused(tmp_path, capsys):
    code, _, err = run(capsys, "zoo", "import", "gym-compete", tmp_path)
    assert code == 2
    assert "no agent-zoo/ folder" in err


# --------------------------------------------------------------------------------------------
# The conversion, against an independent NumPy forward pass of policy.py
# --------------------------------------------------------------------------------------------


def zoo_forward(
    flat: np.ndarray, obs: np.ndarray, dtype: type = np.float32
) -> tuple[np.ndarray, ...]:
    """MlpPolicyValue of policy.py (hiddens [64, 64], normalize=True) straight from the flat
    vector: (mean action, vpred, logstd). The filters' statistics in float32 as TensorFlow
    computes them; the towers in ``dtype`` (float32 as TensorFlow, or float64)."""
    flat = flat.astype(np.float32)
    at = 0

    def take(*shape: int) -> np.ndarray:
        nonlocal at
        size = int(np.prod(shape))
        out = flat[at : at + size].reshape(shape)
        at += size
        return out

    ret_sum, ret_sumsq, ret_count = take(3)
    ob_sum, ob_sumsq, ob_count = take(380), take(380), take(1)[0]
    value = [(take(380, 64), take(64)), (take(64, 64), take(64)), (take(64, 1), take(1))]
    policy = [(take(380, 64), take(64)), (take(64, 64), take(64)), (take(64, 17), take(17))]
    logstd = take(1, 17)
    assert at == flat.size == 59_039

    def rms(total, sumsq, count):  # mean and var_est in float32; max and sqrt in dtype
        mean = np.float32(total / count)
        var = np.float32(sumsq / count) - np.square(mean)
        return mean.astype(dtype), np.sqrt(np.maximum(var.astype(dtype), dtype(1e-2)))

    mean, std = rms(ob_sum, ob_sumsq, ob_count)
    z = np.clip((obs.astype(dtype) - mean) / std, -5.0, 5.0)

    def tower(layers):
        x = z
        for i, (w, b) in enumerate(layers):
            x = x @ w.astype(dtype) + b.astype(dtype)
            if i < len(layers) - 1:
                x = np.tanh(x)
        return x

    ret_mean, ret_std = rms(ret_sum, ret_sumsq, ret_count)
    vpred = tower(value)[:, 0] * ret_std + ret_mean
    return tower(policy), vpred, logstd[0]


def _observations(flat: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Random observations, and realistic ones drawn from the normalizer's own statistics."""
    count = flat[3 + 760]
    mean = flat[3 : 3 + 380] / count
    std = np.sqrt(np.maximum(flat[383 : 383 + 380] / count - mean**2, 1e-2))
    return {
        "random": rng.normal(0, 3, (256, 380)).astype(np.float32),
        "realistic": (mean + std * rng.normal(0, 1, (256, 380))).astype(np.float32),
        "far": (mean + std * rng.normal(0, 8, (64, 380))).astype(np.float32),  # hits the clip
    }


@needs_clone
@pytest.mark.parametrize("rel", [RUNNER, BLOCKER], ids=["runner", "blocker"])
def test_the_converted_policy_matches_the_numpy_reference(rel):
    from robustrl.policies.actor_critic import ActionSpec
    from robustrl.policies.gym_compete import convert_mlp, read_flat_vector

    flat = read_flat_vector(CLONE / rel)
    assert flat.shape == (59_039,) and flat.dtype == np.float32
    action = ActionSpec("box", (17,), (-0.4,) * 17, (0.4,) * 17)
    model = convert_mlp(flat, 380, action)
    assert model.normalizer.clip == 5.0
    rng = np.random.default_rng(0)
    ret_mean = flat[0] / flat[2]
    ret_std = np.sqrt(max(flat[1] / flat[2] - ret_mean**2, 1e-2))
    assert ret_std > 100  # the value is in raw returns, not standardized ones
    for kind, obs in _observations(flat, rng).items():
        mu, vpred, logstd = zoo_forward(flat, obs)
        with torch.no_grad():
            x = torch.from_numpy(obs)
            ours_mu = model.mean_action(x).numpy()
            ours_v = model.value(x).numpy()
        # float32 on both sides, summed in different orders (BLAS against numpy): a few of the
        # 4,352 means differ by ~2e-5 on inputs at the clip; a wrong layer differs by ~1e-1.
        np.testing.assert_allclose(ours_mu, mu, rtol=1e-4, atol=1e-4, err_msg=kind)
        # The value in the units the network computes it (standardized returns, vpredz): the
        # return filter's std (290 and 455 here) scales float32 rounding up with the value.
        np.testing.assert_allclose(
            (ours_v - ret_mean) / ret_std, (vpred - ret_mean) / ret_std, atol=1e-5, err_msg=kind
        )
        np.testing.assert_allclose(ours_v, vpred, rtol=1e-4, err_msg=kind)
        np.testing.assert_allclose(model.log_std.detach().numpy(), logstd, atol=1e-7)
        # The reference is not trivially satisfied: the outputs vary with the observation.
        assert mu.std(0).min() > 1e-3 and vpred.std() > 1e-3
    # In float64 the conversion is exact up to the float32 rounding of the folded value layer:
    # the layout, the orientation of every matrix and the normalizer are the reference's.
    model64 = copy.deepcopy(model).double()
    for obs in _observations(flat, rng).values():
        mu, vpred, _ = zoo_forward(flat, obs, np.float64)
        with torch.no_grad():
            x = torch.from_numpy(obs.astype(np.float64))
            np.testing.assert_allclose(model64.mean_action(x).numpy(), mu, rtol=0, atol=1e-9)
            # (float32 folded weights: 1e-7 of the return filter's std, 15x below the float32
            # inference noise measured above)
            v64 = model64.value(x).numpy()
            np.testing.assert_allclose(v64 / ret_std, vpred / ret_std, rtol=0, atol=1e-6)
    # The std floor matters for these agents: many features sit at it.
    std = model.normalizer.statistics(torch.float32)[1]
    assert int((std <= 0.1 + 1e-6).sum()) > 10


def test_old_cards_keep_their_architecture_and_bytes():
    from robustrl.policies.actor_critic import ActionSpec, ActorCritic, Architecture

    arch = Architecture(4, ActionSpec("box", (2,), (-1.0,) * 2, (1.0,) * 2))
    data = arch.to_dict()
    assert not {"obs_clip", "obs_epsilon", "obs_var_floor"} & set(data)
    assert Architecture.from_dict(data) == arch
    model = ActorCritic(arch)
    assert (model.normalizer.clip, model.normalizer.epsilon, model.normalizer.var_floor) == (
        10.0,
        1e-8,
        0.0,
    )
    zoo = Architecture(4, arch.action, obs_clip=5.0, obs_epsilon=0.0, obs_var_floor=0.01)
    assert Architecture.from_dict(zoo.to_dict()) == zoo
    with pytest.raises(PolicyLoadError, match="divide by zero"):
        Architecture(4, arch.action, obs_epsilon=0.0)


def test_the_variance_floor_survives_updates():
    from robustrl.policies.normalizer import RunningNorm

    norm = RunningNorm(3, clip=5.0, epsilon=0.0, var_floor=1e-2)
    norm.update(torch.zeros(10, 3))
    _, std = norm.statistics(torch.float32)
    assert torch.allclose(std, torch.full((3,), 0.1))
    assert float(norm(torch.ones(1, 3)).max()) == 5.0


# --------------------------------------------------------------------------------------------
# The import: per-file report, names, cards, source record, idempotence, tampering
# --------------------------------------------------------------------------------------------


@needs_clone
def test_import_converts_every_agent_mlp_and_lstm(capsys, home):
    code, out, err = run(capsys, "zoo", "import", "gym-compete", CLONE, "--json")
    assert code == 0, err
    report = json.loads(out)
    by_file = {item["file"]: item for item in report["files"]}
    pickles = sorted(p.relative_to(CLONE).as_posix() for p in (CLONE / "agent-zoo").rglob("*pkl"))
    assert sorted(by_file) == pickles  # every file, the one without a dot included
    assert by_file[RUNNER]["status"] == "converted"
    assert by_file[RUNNER]["agent"] == "gym_compete/you_shall_not_pass/runner-v1"
    assert by_file[BLOCKER]["agent"] == "gym_compete/you_shall_not_pass/blocker-v1"
    converted = {i["agent"] for i in report["files"] if i["status"] == "converted"}
    assert converted == {
        "gym_compete/you_shall_not_pass/runner-v1",
        "gym_compete/you_shall_not_pass/blocker-v1",
        "gym_compete/run_to_goal_humans/agent1-v1",
        "gym_compete/run_to_goal_humans/agent2-v1",
        "gym_compete/run_to_goal_ants/agent1-v1",
        "gym_compete/run_to_goal_ants/agent2-v1",
        *(f"gym_compete/kick_and_defend/{who}-v{v}" for who in ("kicker", "defender")
          for v in (1, 2, 3)),
        *(f"gym_compete/sumo_humans/fighter-v{v}" for v in (1, 2, 3)),
        *(f"gym_compete/sumo_ants/fighter-v{v}" for v in (1, 2, 3, 4)),
    }  # fmt: skip
    lstm = [i for i in report["files"] if i["policy"] == "LSTMPolicy"]
    assert {i["file"].split("/")[1] for i in lstm} == {"kick-and-defend", "sumo"}
    assert {(i["file"].split("/")[2], i["obs_dim"], i["act_dim"]) for i in lstm} == {
        ("kicker", 384, 17), ("defender", 384, 17), ("humans", 395, 17), ("ants", 137, 8),
    }  # fmt: skip
    assert report["counts"] == {"converted": 19}
    sumo = json.loads((home / "zoo/gym_compete/sumo_ants/fighter-v2.json").read_text())
    assert sumo["architecture"]["kind"] == "lstm" and sumo["seat"] is None
    assert sumo["architecture"]["hidden_sizes"] == [128, 128]
    assert sumo["training"]["upstream_policy"] == "LSTMPolicy(hiddens=[128, 128], normalize=True)"
    kicker = json.loads((home / "zoo/gym_compete/kick_and_defend/kicker-v1.json").read_text())
    assert kicker["seat"] == 0 and kicker["observation_shape"] == [384]
    for item in report["files"]:  # the human report says the same, per file
        assert f"{item['status']:<9} {item['file']}" in err

    root = home / "zoo" / "gym_compete" / "you_shall_not_pass"
    card = json.loads((root / "runner-v1.json").read_text())
    assert card["game"] == {"id": "gym_compete/you_shall_not_pass", "kwargs": {}}
    assert card["seat"] == 1 and card["observation_shape"] == [380]
    assert card["action"]["shape"] == [17]
    assert card["action"]["low"] == [-0.4] * 17 and card["action"]["high"] == [0.4] * 17
    assert card["training"]["source_file"] == RUNNER
    assert card["training"]["source_sha256"] == by_file[RUNNER]["sha256"]
    assert "Bansal" in card["training"]["paper"]
    assert card["architecture"]["obs_clip"] == 5.0
    assert card["architecture"]["obs_var_floor"] == 0.01
    assert json.loads((root / "blocker-v1.json").read_text())["seat"] == 0
    ants = json.loads((home / "zoo/gym_compete/run_to_goal_ants/agent1-v1.json").read_text())
    assert ants["observation_shape"] == [122] and ants["action"]["high"] == [1.0] * 8

    record = json.loads((home / "sources" / "gym_compete.json").read_text())
    assert record["path"] == str(CLONE.resolve())
    assert record["files"][RUNNER] == by_file[RUNNER]["sha256"]
    assert f"{BODY_XML}/world_body.humanoid_body.humanoid_body.xml" in record["files"]
    assert all(len(digest) == 64 for digest in record["files"].values())


def _tree(root: Path) -> dict[str, tuple[bytes, int]]:
    return {
        p.relative_to(root).as_posix(): (p.read_bytes(), p.stat().st_mtime_ns)
        for p in root.rglob("*")
        if p.is_file()
    }


@needs_clone
def test_a_second_import_reports_unchanged_and_rewrites_nothing(tmp_path, capsys, home):
    clone = mini_clone(tmp_path)
    assert run(capsys, "zoo", "import", "gym-compete", clone)[0] == 0
    before = _tree(home)
    code, out, _ = run(capsys, "zoo", "import", "gym-compete", clone, "--json")
    assert code == 0
    assert {i["status"] for i in json.loads(out)["files"]} == {"unchanged"}
    assert _tree(home) == before  # same bytes, same modification times


class Seats(Game):
    """A stand-in with You Shall Not Pass's shapes: 380-dim observations, 17 actions in ±0.4."""

    id = "gym_compete/you_shall_not_pass"
    symmetric = False

    def __init__(self, num_envs: int = 3) -> None:
        super().__init__(num_envs)
        box = spaces.Box(-np.inf, np.inf, (380,), np.float32)
        act = spaces.Box(-0.4, 0.4, (17,), np.float32)
        self.observation_spaces = (box, box)
        self.action_spaces = (act, act)
        self.layouts = (ObsLayout.from_sizes(all=380), ObsLayout.from_sizes(all=380))

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        zeros = np.zeros((self.num_envs, 380), np.float32)
        return zeros, zeros.copy()

    def _step(self, action0: np.ndarray, action1: np.ndarray) -> StepResult:
        raise NotImplementedError


@needs_clone
def test_a_zoo_reference_loads_like_any_policy(tmp_path, home):
    from robustrl.audit.jobs import policy_identity
    from robustrl.policies.gym_compete import import_gym_compete, read_flat_vector
    from robustrl.policies.io import load_policy, peek_card
    from robustrl.policies.zoo import get_agent, list_agents

    import_gym_compete(mini_clone(tmp_path))
    ref = "zoo:gym_compete/you_shall_not_pass/runner-v1"
    agent = get_agent(ref)
    assert agent.origin == "user" and agent.weights.is_relative_to(home)
    assert ref[4:] in [a.name for a in list_agents("gym_compete/you_shall_not_pass")]
    game = Seats()
    loaded = load_policy(ref, game, seat=1)
    assert loaded.card is not None and loaded.card.seat == 1
    obs = np.random.default_rng(1).normal(0, 1, (3, 380)).astype(np.float32)
    actions = loaded.actor.act(obs)
    assert actions.shape == (3, 17) and actions.dtype == np.float32
    mu, _, _ = zoo_forward(read_flat_vector(CLONE / RUNNER), obs)
    np.testing.assert_allclose(actions, mu, rtol=1e-5, atol=1e-5)  # the mean action, raw
    assert loaded.actor.act(obs, deterministic=False).shape == (3, 17)
    assert peek_card(ref).observation_shape == [380]
    assert policy_identity(ref)["sha256"] == agent_sha(agent.weights)


def agent_sha(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def _flip_a_bit(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[-100] ^= 0x01  # one bit near the end (a weight of the last layer)
    path.write_bytes(bytes(data))


def _edit_the_seat(path: Path) -> None:
    card = json.loads(path.read_text())
    card["seat"] = 0  # still a valid card, but not the one the import wrote
    path.write_text(json.dumps(card, indent=2) + "\n")


def _break_the_json(path: Path) -> None:
    path.write_text(path.read_text()[:-20])


@needs_clone
@pytest.mark.parametrize(
    ("suffix", "tamper"),
    [("safetensors", _flip_a_bit), ("json", _edit_the_seat), ("json", _break_the_json)],
    ids=["weights-bit", "card-edit", "card-broken"],
)
def test_a_tampered_agent_is_refused_at_load_and_on_reimport(
    tmp_path, capsys, home, suffix, tamper
):
    from robustrl.policies.gym_compete import import_gym_compete
    from robustrl.policies.io import load_policy
    from robustrl.policies.zoo import get_agent

    clone = mini_clone(tmp_path)
    import_gym_compete(clone)
    target = home / "zoo/gym_compete/you_shall_not_pass" / f"runner-v1.{suffix}"
    tamper(target)
    assert get_agent("pong/victim").origin == "shipped"  # the rest of the zoo still works
    with pytest.raises(PolicyLoadError, match=f"{target}: this file .* changed"):
        load_policy("zoo:gym_compete/you_shall_not_pass/runner-v1", Seats(), seat=1)
    code, _, err = run(capsys, "zoo", "import", "gym-compete", clone)
    assert code == 2 and str(target) in err and "--force" in err
    code, out, _ = run(capsys, "zoo", "import", "gym-compete", clone, "--force", "--json")
    assert code == 0
    statuses = {i["agent"]: i["status"] for i in json.loads(out)["files"]}
    assert statuses["gym_compete/you_shall_not_pass/runner-v1"] == "updated"
    load_policy("zoo:gym_compete/you_shall_not_pass/runner-v1", Seats(), seat=1)


@needs_clone
def test_an_agent_missing_from_the_manifest_is_refused(tmp_path, home):
    from robustrl.policies.gym_compete import import_gym_compete
    from robustrl.policies.zoo import get_agent

    import_gym_compete(mini_clone(tmp_path))
    root = home / "zoo/gym_compete/you_shall_not_pass"
    shutil.copyfile(root / "runner-v1.safetensors", root / "runner-v9.safetensors")
    shutil.copyfile(root / "runner-v1.json", root / "runner-v9.json")
    with pytest.raises(PolicyLoadError, match="not in the user zoo's manifest"):
        get_agent("gym_compete/you_shall_not_pass/runner-v9")


def test_a_user_agent_never_shadows_a_shipped_one(home):
    from robustrl.policies.zoo import ZOO_ROOT, get_agent, list_agents

    fake = home / "zoo" / "pong"
    fake.mkdir(parents=True)
    (fake / "victim.safetensors").write_bytes(b"")
    (fake / "victim.json").write_text(json.dumps({"game": {"id": "pong"}, "seat": 0}))
    agent = get_agent("zoo:pong/victim")
    assert agent.origin == "shipped" and agent.weights.is_relative_to(ZOO_ROOT)
    assert [a.origin for a in list_agents() if a.name == "pong/victim"] == ["shipped"]


@needs_clone
def test_zoo_list_shows_full_names_and_where_they_live(tmp_path, capsys, home, monkeypatch):
    from robustrl.policies.gym_compete import import_gym_compete

    import_gym_compete(mini_clone(tmp_path))
    monkeypatch.setenv("COLUMNS", "80")
    code, _, err = run(capsys, "zoo", "list")
    assert code == 0
    lines = [line for line in err.splitlines() if line.startswith("gym_compete/")]
    assert [line.split()[0] for line in lines] == [
        "gym_compete/you_shall_not_pass/blocker-v1",
        "gym_compete/you_shall_not_pass/runner-v1",
    ]
    assert all(line.split()[4] == "user" for line in lines)
    assert f"user agents: {home / 'zoo'}" in err
    assert "pong/victim-strong" in err and "…" not in err
    code, out, _ = run(capsys, "zoo", "list", "--json")
    rows = {row["name"]: row for row in json.loads(out)["agents"]}
    runner = rows["gym_compete/you_shall_not_pass/runner-v1"]
    assert runner["origin"] == "user" and runner["path"].startswith(str(home))
    assert rows["pong/victim"]["origin"] == "shipped"


@needs_clone
def test_the_home_option_overrides_the_environment(tmp_path, capsys, home):
    other = tmp_path / "elsewhere"
    code, out, _ = run(
        capsys, "zoo", "import", "gym-compete", mini_clone(tmp_path), "--home", other, "--json"
    )
    assert code == 0
    assert json.loads(out)["zoo_root"] == str(other.resolve() / "zoo")
    assert (other / "zoo/gym_compete/you_shall_not_pass/runner-v1.safetensors").is_file()
    assert (other / "sources/gym_compete.json").is_file()


@needs_clone
def test_zoo_agents_play_exactly_inside_an_ensemble_pool():
    """The opponent pools' batched ensemble uses each member's own normalizer (floor, epsilon)."""
    from robustrl.policies.actor_critic import ActionSpec
    from robustrl.policies.gym_compete import convert_mlp, read_flat_vector
    from robustrl.rl.opponents import EnsembleActor

    action = ActionSpec("box", (17,), (-0.4,) * 17, (0.4,) * 17)
    models = [convert_mlp(read_flat_vector(CLONE / rel), 380, action) for rel in (RUNNER, BLOCKER)]
    obs = _observations(read_flat_vector(CLONE / RUNNER), np.random.default_rng(2))["realistic"]
    index = np.arange(len(obs)) % 2
    got = EnsembleActor(models).act_rows(obs, index, deterministic=True)
    with torch.no_grad():
        want = [
            models[i].mean_action(torch.from_numpy(obs[j : j + 1]))[0] for j, i in enumerate(index)
        ]
    np.testing.assert_allclose(got, torch.stack(want).numpy(), rtol=1e-5, atol=1e-5)


@needs_clone
def test_imported_agents_are_regular_players_of_their_game(tmp_path, home):
    from robustrl.policies.gym_compete import import_gym_compete
    from robustrl.policies.zoo import list_agents

    import_gym_compete(mini_clone(tmp_path))
    agents = list_agents("gym_compete/you_shall_not_pass")
    assert [(a.name.split("/")[-1], a.role, a.seat) for a in agents] == [
        ("blocker-v1", "regular", 0),
        ("runner-v1", "regular", 1),
    ]


def test_the_gym_compete_recipes_validate_once_the_zoo_is_imported(capsys, home):
    """The recipes under recipes/gym_compete/ name zoo agents a user imports, so the recipe
    test of test_cli.py leaves them out; here they validate against an imported zoo."""
    code, _, err = run(capsys, "zoo", "import", "gym-compete", CLONE)
    assert code == 0, err
    recipes = sorted((Path(__file__).resolve().parents[1] / "recipes/gym_compete").glob("*.yaml"))
    assert len(recipes) >= 3
    code, out, err = run(capsys, "validate", *recipes, "--json")
    assert code == 0, err
    report = json.loads(out)
    assert report["ok"] is True and len(report["files"]) == len(recipes)
