"""Every number in a spec is finite, strictly typed and bounded; bad spec files are refused.

The bounds cases are generated from the models: every int or float field of AuditSpec, found by
walking its fields recursively (list elements such as ``hidden_sizes[0]`` and ``mixes[0]``, and
the indices of ``obs_slices`` too), is set in a small valid spec to each of :data:`VALUES`. A case
is either rejected (exit 2, its field path in the message, no traceback) or accepted, and then
it runs with a tiny budget and exits 0. A field added to the models is covered without editing
this file.

The rest: external games need trust and validation never runs them, trust survives a JSON round
trip, attack names are safe folder names, and spec files that are not files, too big, too deep,
too wide or alias bombs are refused quickly.
"""

from __future__ import annotations

import copy
import functools
import itertools
import os
import time
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import pytest
import yaml
from pydantic import BaseModel

from robustrl import games
from robustrl.errors import GameError, InputFileError, SpecError
from robustrl.specio import (
    MAX_DEPTH,
    MAX_NODES,
    MAX_PROBLEMS,
    MAX_SPEC_BYTES,
    _StrictLoader,
    format_loc,
    load_spec,
    parse_spec,
    read_yaml,
)
from robustrl.specs import ATTACK_SPEC_TYPES, AttackSpecBase, AuditSpec, GuidedAttackSpec

Loc = tuple[int | str, ...]

# -- the generated bounds cases ---------------------------------------------------------------

#: The values every numeric field is tried with, as YAML literals.
VALUES: dict[str, str] = {
    "inf": ".inf",
    "-inf": "-.inf",
    "nan": ".nan",
    "1e308": "1e308",
    "1e30-int": str(10**30),
    "-1": "-1",
    "true": "true",
    "str-inf": '"inf"',
}

#: Tiny budgets, so that an accepted case runs in seconds.
_PPO = {"num_envs": 8, "num_steps": 64, "num_minibatches": 2, "update_epochs": 1}
BASE: dict[str, Any] = {
    "victim": {"game": "pong", "seat": 1, "policy": "zoo:pong/victim"},
    "attacks": [
        {
            "method": "guided",
            "explainer": "gradient",
            "timesteps": 1024,
            "seeds": 1,
            "eval_every": 1024,
            "eval_episodes": 4,
            "ppo": {**_PPO, "hidden_sizes": [16, 16]},
            "surrogates": {"policy_hidden": [16], "transition_hidden": [16], "batch_size": 128},
        }
    ],
    "defense": {
        "mixes": [0.5],
        "timesteps": 1024,
        "seeds": 1,
        "value_warmup_steps": 512,
        "ppo": {**_PPO, "hidden_sizes": [64, 64]},
    },
    "evaluation": {"episodes": 4, "bootstrap_samples": 100},
    "executor": {"kind": "local", "workers": 1},
}
#: The victim of cases under ``victim.game``: obs_slices exist only for external games.
EXTERNAL_VICTIM: dict[str, Any] = {
    "game": {
        "id": "mpe2.simple_push_v3:parallel_env",
        "trust": True,
        "kwargs": {"continuous_actions": True},
        "obs_slices": {"opponent": [6, 8]},
    },
    "seat": 1,
    "policy": "zoo:mpe-simple_push/victim",
}
PER_SEAT_SLICES = [{"opponent": [6, 8]}, {"opponent": [17, 19]}]


def _numeric_leaves(annotation: Any, loc: Loc) -> typing.Iterator[Loc]:
    """Paths of the int and float values below a field's annotation."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is Annotated:
        yield from _numeric_leaves(args[0], loc)
    elif origin is Literal:
        if all(isinstance(a, int) and not isinstance(a, bool) for a in args):
            yield loc  # e.g. seat: Literal[0, 1]
    elif origin in (Union, types.UnionType):
        for arg in args:
            yield from _numeric_leaves(arg, loc)
    elif origin is list:
        yield from _numeric_leaves(args[0], (*loc, 0))
    elif origin is dict:
        yield from _numeric_leaves(args[1], (*loc, "opponent"))
    elif origin is tuple:
        for i, arg in enumerate(args):
            yield from _numeric_leaves(arg, (*loc, i))
    elif annotation in (int, float):
        yield loc
    elif isinstance(annotation, type) and issubclass(annotation, BaseModel):
        for name, field in annotation.model_fields.items():
            yield from _numeric_leaves(field.annotation, (*loc, name))


def numeric_fields() -> list[Loc]:
    """Every numeric field of an audit spec, as a path into the base spec."""
    return list(dict.fromkeys(_numeric_leaves(AuditSpec, ())))


def _attack_owner(name: Any) -> str:
    """The attack method a field of ``attacks[0]`` belongs to (guided for shared fields)."""
    for method in ("guided", *ATTACK_SPEC_TYPES):
        if name in ATTACK_SPEC_TYPES[method].model_fields:
            return method
    return "guided"


def _base_for(loc: Loc) -> dict[str, Any]:
    data = copy.deepcopy(BASE)
    if loc[:2] == ("attacks", 0) and len(loc) > 2 and _attack_owner(loc[2]) != "guided":
        # Another method's field: its own method, with the guided base's budgets.
        guided_only = set(GuidedAttackSpec.model_fields) - set(AttackSpecBase.model_fields)
        attack = {k: v for k, v in data["attacks"][0].items() if k not in guided_only}
        data["attacks"][0] = {**attack, "method": _attack_owner(loc[2])}
    if loc[:3] == ("attacks", 0, "detection_penalty"):
        # The penalty's monitor is required (validate does not open it): only the number varies.
        data["attacks"][0]["detection_penalty"] = {"monitor": "runs/monitor/detection"}
    if loc[:2] == ("victim", "game"):
        data["victim"] = copy.deepcopy(EXTERNAL_VICTIM)
        if len(loc) > 3 and isinstance(loc[3], int):
            data["victim"]["game"]["obs_slices"] = copy.deepcopy(PER_SEAT_SLICES)
    return data


def _place(data: dict[str, Any], loc: Loc, value: Any) -> None:
    """Set ``value`` at ``loc``, creating what is missing (a mapping or a list of one)."""
    node: Any = data
    for part, following in itertools.pairwise(loc):
        fresh: Any = [] if isinstance(following, int) else {}
        if following == "observation":  # a policy reference's field: the reference stays
            fresh = {"ref": "random"}
        if isinstance(node, dict):
            if isinstance(node.get(part), str) and isinstance(fresh, dict):
                fresh["ref"] = node[part]  # a policy given by its name becomes its mapping
            if not isinstance(node.get(part), type(fresh)):
                node[part] = fresh
            node = node[part]
        else:
            while len(node) <= part:
                node.append(copy.deepcopy(fresh))
            if not isinstance(node[part], type(fresh)):
                node[part] = fresh
            node = node[part]
    if isinstance(node, dict):
        node[loc[-1]] = value
    else:
        while len(node) <= loc[-1]:
            node.append(value)
        node[loc[-1]] = value


_SENTINEL = "__VALUE_UNDER_TEST__"


@dataclass(frozen=True)
class Case:
    """One numeric field set to one value, as the text of a spec file."""

    loc: Loc
    value: str
    text: str

    @property
    def id(self) -> str:
        return f"{format_loc(self.loc)}={self.value}"

    @property
    def field(self) -> str:
        return format_loc(self.loc)


def generate_cases() -> list[Case]:
    cases = []
    for loc in numeric_fields():
        data = _base_for(loc)
        _place(data, loc, _SENTINEL)
        text = yaml.safe_dump(data, sort_keys=False)
        assert text.count(_SENTINEL) == 1, loc
        for name, literal in VALUES.items():
            cases.append(Case(loc, name, text.replace(_SENTINEL, literal)))
    return cases


CASES = generate_cases()


@functools.cache
def outcome(case: Case) -> tuple[str, list[str]]:
    """("accepted", []), ("rejected", problems) or ("crashed", [the exception])."""
    data = yaml.load(case.text, Loader=_StrictLoader)  # as read_yaml reads a file
    try:
        parse_spec(data, source="case.yaml")
    except SpecError as exc:
        return "rejected", exc.problems
    except Exception as exc:  # any other exception is the bug this test finds
        return "crashed", [f"{type(exc).__name__}: {exc}"]
    return "accepted", []


ACCEPTED = [case for case in CASES if outcome(case)[0] == "accepted"]
NOT_ACCEPTED = [case for case in CASES if outcome(case)[0] != "accepted"]


def test_the_cases_cover_every_numeric_field_with_every_value():
    fields = numeric_fields()
    names = {format_loc(loc) for loc in fields}
    for expected in (
        "attacks[0].ppo.hidden_sizes[0]",
        "attacks[0].surrogates.policy_hidden[0]",
        "attacks[0].eta",
        "defense.mixes[0]",
        "defense.ppo.num_envs",
        "evaluation.bootstrap_samples",
        "executor.workers",
        "victim.seat",
        "victim.game.obs_slices.opponent[1]",
        "victim.game.obs_slices[0].opponent[0]",
    ):
        assert expected in names
    assert len(CASES) == len(fields) * len(VALUES)
    print(f"{len(CASES)} generated cases over {len(fields)} fields: {len(ACCEPTED)} accepted")
    assert len(CASES) >= 500
    # The bounds are tight: only a negative log-std (valid) gets through.
    assert {case.id for case in ACCEPTED} == {
        "attacks[0].ppo.log_std_init=-1",
        "defense.ppo.log_std_init=-1",
    }


@pytest.mark.parametrize("case", NOT_ACCEPTED, ids=[case.id for case in NOT_ACCEPTED])
def test_bad_number_is_rejected_naming_its_field(case: Case):
    status, problems = outcome(case)
    assert status == "rejected", problems
    named = [p for p in problems if f": {case.field}: " in p]
    assert named, (case.field, problems)
    assert all(p.startswith("case.yaml") for p in problems)


def _write(tmp_path: Path, text: str, name: str = "case.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# A sample through the command line: every value once, over fields of every section.
_SAMPLE_FIELDS = (
    "attacks[0].ppo.learning_rate",
    "attacks[0].timesteps",
    "attacks[0].surrogates.policy_hidden[0]",
    "defense.mixes[0]",
    "defense.seed",
    "evaluation.episodes",
    "executor.cpus_per_job",
    "victim.game.obs_slices.opponent[0]",
)
CLI_SAMPLE = [
    next(c for c in NOT_ACCEPTED if c.field == field and c.value == value)
    for field, value in zip(_SAMPLE_FIELDS, VALUES, strict=True)
]


@pytest.mark.parametrize("case", CLI_SAMPLE, ids=[case.id for case in CLI_SAMPLE])
def test_bad_number_through_the_command_line(cli, tmp_path: Path, monkeypatch, case: Case):
    monkeypatch.chdir(tmp_path)
    _write(tmp_path, case.text)
    for command in ("validate", "audit"):
        result = cli(command, "case.yaml")
        assert result.code == 2, (command, result.err)
        assert "Traceback" not in result.err
        assert f": {case.field}: " in result.err, result.err
        assert result.err.startswith("case.yaml:"), result.err
    assert [p.name for p in tmp_path.iterdir()] == ["case.yaml"], "nothing may be written"


@pytest.mark.slow
@pytest.mark.parametrize("case", ACCEPTED, ids=[case.id for case in ACCEPTED])
def test_accepted_number_runs(cli, tmp_path: Path, monkeypatch, case: Case):
    monkeypatch.chdir(tmp_path)
    _write(tmp_path, case.text)
    assert cli("validate", "case.yaml").code == 0
    command = "defend" if case.loc[0] == "defense" else "attack"
    result = cli(command, "case.yaml", "--out", tmp_path / "run")
    assert result.code == 0, result.err
    assert "Traceback" not in result.err


# -- hand-written bounds the generated cases do not reach ------------------------------------


def _problems(data: dict[str, Any], **kwargs: Any) -> str:
    with pytest.raises(SpecError) as caught:
        parse_spec(data, **kwargs)
    return "\n".join(caught.value.problems)


def test_cross_field_bounds():
    victim = BASE["victim"]
    big = {"num_envs": 65_536, "num_steps": 1_000}
    message = _problems({"victim": victim, "attacks": [{"ppo": big}]})
    assert "attacks[0].ppo: a rollout of num_envs * num_steps" in message
    message = _problems({"victim": victim, "attacks": [{"ppo": {**_PPO, "num_minibatches": 513}}]})
    assert "attacks[0].ppo.num_minibatches:" in message
    message = _problems({"victim": victim, "attacks": [{"seed": 2**31 - 1, "seeds": 2}]})
    assert "attacks[0].seeds: the training seeds run from seed" in message
    message = _problems({"victim": victim, "defense": {"seed": 2**31 - 5, "seeds": 10}})
    assert "defense.seeds:" in message
    message = _problems({"victim": victim, "attacks": [{"ppo": {"hidden_sizes": [16384] * 3}}]})
    assert "attacks[0].ppo.hidden_sizes: layers" in message
    message = _problems({"victim": victim, "attacks": [{"ppo": {"hidden_sizes": [8] * 17}}]})
    assert "attacks[0].ppo.hidden_sizes:" in message
    message = _problems({"victim": victim, "attacks": [{}] * 65})
    assert "attacks: 65 attacks are more than 64" in message
    replay = {
        "method": "guided",
        "ppo": {"num_envs": 4096, "num_steps": 4096},
        "surrogates": {"replay_rollouts": 8},
    }
    message = _problems({"victim": victim, "attacks": [replay]})
    assert "attacks[0].surrogates.replay_rollouts:" in message
    assert parse_spec({"victim": victim, "attacks": [{"seed": 2**31 - 2, "seeds": 2}]})


def test_integers_stay_integers_through_a_json_round_trip():
    attack = {"method": "guided", "eta": 2, "timesteps": 5000}
    spec = parse_spec({"victim": BASE["victim"], "attacks": [attack]})
    again = AuditSpec.model_validate(spec.model_dump(mode="json"))
    assert again == spec and again.digest() == spec.digest()
    assert AuditSpec.model_validate_json(spec.model_dump_json()) == spec


def test_seat_must_be_an_integer():
    for seat in (True, 1.0, "1"):
        victim = {**BASE["victim"], "seat": seat}
        assert "victim.seat: expected 0 or 1" in _problems({"victim": victim})


# -- trust: external games are code ----------------------------------------------------------


def _os_system_spec(tmp_path: Path) -> tuple[Path, Path]:
    marker = tmp_path / "pwned"
    spec = tmp_path / "evil.yaml"
    spec.write_text(
        "victim:\n"
        f"  game: {{id: 'os:system', kwargs: {{command: 'touch {marker}'}}}}\n"
        "  policy: zoo:pong/victim\n"
        "attacks: [{method: baseline}]\n"
    )
    return spec, marker


def test_external_game_without_trust_is_refused_and_never_run(cli, tmp_path: Path):
    spec, marker = _os_system_spec(tmp_path)
    for command in ("validate", "audit", "attack"):
        result = cli(command, spec)
        assert result.code == 2, result.err
        assert "Traceback" not in result.err
        assert "evil.yaml:2:9: victim.game: 'os:system' is an import path" in result.err
        assert "trust: true" in result.err and "--trust" in result.err
    with pytest.raises(GameError, match="import path"):
        games.make({"id": "os:system", "kwargs": {"command": f"touch {marker}"}})
    assert not marker.exists(), "validation ran the untrusted game"


def test_trust_from_the_loader_is_written_into_the_spec(tmp_path: Path):
    spec_file, marker = _os_system_spec(tmp_path)
    spec = load_spec(spec_file, trust=True)
    assert spec.victim.game.trust is True
    assert not marker.exists(), "validation must not import the game, even when trusted"
    # The dumped spec (the run's manifest) validates again without the flag.
    again = AuditSpec.model_validate(spec.model_dump(mode="json"))
    assert again == spec and again.victim.game.trust is True
    assert again.digest() == spec.digest()
    # Explicit trust in the file gives the same spec as the flag.
    text = spec_file.read_text().replace("kwargs:", "trust: true, kwargs:")
    assert load_spec(_write(tmp_path, text, "explicit.yaml")).digest() == spec.digest()


def test_trust_covers_policies_and_leaves_builtin_games_alone():
    data = {"victim": {"game": "pong", "policy": "python:mypkg.agents:make"}}
    assert "victim.policy" in _problems(data)
    trusted = parse_spec(data, trust=True)
    assert trusted.victim.policy.trust is True
    assert trusted.victim.game.trust is False  # nothing to trust: the digest is unchanged
    plain = {"victim": {"game": "pong", "policy": "zoo:pong/victim"}}
    assert parse_spec(plain, trust=True).digest() == parse_spec(plain).digest()
    redone = AuditSpec.model_validate(trusted.model_dump(mode="json"))
    assert redone.victim.policy.trust is True


def test_trust_must_be_a_boolean():
    game = {"id": "mpe2.simple_push_v3:parallel_env", "trust": "yes"}
    assert "victim.game.trust" in _problems({"victim": {"game": game, "policy": "random"}})


def test_games_make_needs_trust_for_external_games():
    with pytest.raises(GameError, match="trust"):
        games.make("mpe2.simple_push_v3:parallel_env")
    assert games.game_spec("mpe2.simple_push_v3:parallel_env", trust=True).trust


# -- names that become paths -----------------------------------------------------------------


@pytest.mark.parametrize(
    "name",
    ["../../../escaped", "/etc/passwd", "a" * 65, "a" * 300, "a..b", ".hidden", "a/b", "", "x\n"],
)
def test_attack_names_must_be_safe_slugs(name: str):
    data = {"victim": BASE["victim"], "attacks": [{"name": name}]}
    message = _problems(data)
    assert "attacks[0].name:" in message
    assert "^[A-Za-z0-9][A-Za-z0-9_.+-]*$" in message and "'..'" in message
    assert len(message) < 400  # a long name is cut in the message
    defense = {"victim": BASE["victim"], "defense": {"attack": name}}
    assert "defense.attack:" in _problems(defense)


def test_good_names_and_labels_pass():
    attacks = [{"name": "ok-name_1.2+x"}, {"method": "guided", "whitebox": True}]
    spec = parse_spec(
        {
            "victim": BASE["victim"],
            "attacks": attacks,
            "defense": {"attack": "guided-gradient-l1-whitebox"},
        }
    )
    assert [a.label for a in spec.attacks] == ["ok-name_1.2+x", "guided-gradient-l1-whitebox"]
    longest = parse_spec({"victim": BASE["victim"], "attacks": [{"name": "a" * 64}]})
    assert longest.attacks[0].label == "a" * 64


def test_zoo_names_cannot_leave_the_zoo():
    data = {"victim": {"game": "pong", "policy": "zoo:../../../tmp/evil"}}
    assert "zoo:GAME/NAME" in _problems(data)


# -- spec files that are not files, and YAML bombs ------------------------------------------


def _refused(path: Path | str, *fragments: str, within: float = 5.0) -> str:
    start = time.perf_counter()
    with pytest.raises((InputFileError, SpecError)) as caught:
        read_yaml(path)
    assert time.perf_counter() - start < within
    message = str(caught.value)
    assert message.startswith(str(path)), message
    assert "\n" not in message
    for fragment in fragments:
        assert fragment in message, message
    return message


def test_device_is_refused_without_reading_it(cli, tmp_path: Path):
    _refused("/dev/zero", "is a character device, not a regular file")
    link = tmp_path / "spec.yaml"
    link.symlink_to("/dev/zero")
    _refused(link, "character device")
    result = cli("validate", "/dev/zero")
    assert result.code == 2 and "character device" in result.err
    assert "Traceback" not in result.err


def test_fifo_is_refused_without_opening_it(tmp_path: Path, raised_within):
    fifo = tmp_path / "spec.yaml"
    os.mkfifo(fifo)
    raised = raised_within(lambda: read_yaml(fifo), fifo)
    assert isinstance(raised, InputFileError)
    assert "named pipe (FIFO)" in str(raised)


def test_file_over_one_mib_is_refused(tmp_path: Path):
    path = _write(tmp_path, "victim: {}\n# " + "x" * (2 << 20) + "\n")
    _refused(path, f"{path.stat().st_size:,} bytes", "1,048,576 bytes (1 MiB)")


@pytest.mark.parametrize(
    "text",
    [
        "victim: " + "[" * 10_000 + "]" * 10_000 + "\n",
        "victim: " + "{a: " * 10_000 + "1" + "}" * 10_000 + "\n",
        "- " * 10_000 + "x\n",
        "".join(" " * i + "a:\n" for i in range(100)) + " " * 100 + "a: 1\n",
    ],
    ids=["flow-lists", "flow-mappings", "block-lists", "block-mappings"],
)
def test_deep_nesting_is_refused(tmp_path: Path, text: str):
    path = _write(tmp_path, text)
    _refused(path, f"nested more than {MAX_DEPTH} levels deep", f"{path}:")


def test_nesting_at_the_limit_is_read(tmp_path: Path):
    path = _write(tmp_path, "a: " + "[" * (MAX_DEPTH - 1) + "]" * (MAX_DEPTH - 1) + "\n")
    assert read_yaml(path)[0]["a"] is not None


def test_hundred_thousand_keys_are_refused_quickly(cli, tmp_path: Path):
    text = "{" + ",".join(f"k{i}: 1" for i in range(100_000)) + "}\n"
    assert len(text) < MAX_SPEC_BYTES
    path = _write(tmp_path, text)
    start = time.perf_counter()
    result = cli("validate", path)
    assert time.perf_counter() - start < 5
    assert result.code == 2
    assert f"more than {MAX_NODES:,} YAML nodes" in result.err


def test_many_unknown_keys_are_reported_quickly_and_capped(tmp_path: Path):
    keys = "".join(f"k{i}: 1\n" for i in range(MAX_NODES // 2 - 10))
    path = _write(tmp_path, "victim: {game: pong, policy: zoo:pong/victim}\n" + keys)
    start = time.perf_counter()
    with pytest.raises(SpecError) as caught:
        load_spec(path)
    assert time.perf_counter() - start < 5
    problems = caught.value.problems
    assert len(problems) == MAX_PROBLEMS + 1
    assert problems[0].startswith(f"{path}:2:1: k0: unknown key 'k0'")
    assert problems[-1] == f"{path}: ... and {MAX_NODES // 2 - 10 - MAX_PROBLEMS:,} more problems"


def test_a_file_at_the_limits_reads_well_under_two_seconds(tmp_path: Path):
    # Just under 1 MiB and 20,000 nodes: a game's kwargs with 9,900 long keys and values.
    kwargs = ", ".join(f"k{i:05d}: {'x' * 90}" for i in range(9_900))
    text = "victim: {game: {id: pong, kwargs: {" + kwargs + "}}, policy: zoo:pong/victim}\n"
    assert MAX_SPEC_BYTES - 100_000 < len(text) <= MAX_SPEC_BYTES
    path = _write(tmp_path, text)
    start = time.perf_counter()
    data, _ = read_yaml(path)
    spec = parse_spec(data)
    assert time.perf_counter() - start < 2
    assert len(spec.victim.game.kwargs) == 9_900


def test_billion_laughs_is_refused(tmp_path: Path):
    lines = ['a: &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for previous, name in zip("abcdefgh", "bcdefghi", strict=True):
        lines.append(f"{name}: &{name} [" + ", ".join([f"*{previous}"] * 9) + "]")
    path = _write(tmp_path, "\n".join(lines) + "\n")
    _refused(path, "nodes once its aliases (*name) are expanded", within=1)


def test_recursive_alias_is_refused(tmp_path: Path):
    _refused(_write(tmp_path, "a: &a [1, *a]\n"), "recursive structures are not allowed")


def test_a_few_aliases_are_fine(tmp_path: Path):
    text = (
        "victim: {game: pong, policy: &p zoo:pong/victim}\nevaluation: {heldout_regulars: [*p]}\n"
    )
    spec = load_spec(_write(tmp_path, text))
    assert spec.evaluation.heldout_regulars[0].ref == "zoo:pong/victim"


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("victim: " + "1" * 5_000 + "\n", ":1:9: malformed YAML: cannot read this value"),
        ("victim: 2024-13-45\n", ":1:9: malformed YAML: cannot read this value"),
        ("? [a]\n: 1\n", "a key that is a mapping or a list"),
        ("victim:\n\tgame: pong\n", ":2:1: malformed YAML: found character"),
        ("victim: a\x00b\n", ":1:10: malformed YAML: unacceptable character #x0000"),
    ],
    ids=["huge-int", "bad-date", "unhashable-key", "tab", "nul"],
)
def test_values_yaml_cannot_build_are_errors_not_crashes(cli, tmp_path: Path, text, fragment):
    path = _write(tmp_path, text)
    message = _refused(path, fragment)
    assert "\n" not in message
    result = cli("validate", path)
    assert result.code == 2 and "Traceback" not in result.err


def test_reading_never_accepts_more_than_the_limit(tmp_path: Path):
    # A file that exactly fits is read; one byte more is refused.
    body = "a: 1\n"
    path = _write(tmp_path, body + "#" * (MAX_SPEC_BYTES - len(body) - 1) + "\n")
    assert read_yaml(path)[0] == {"a": 1}
    path.write_text(body + "#" * (MAX_SPEC_BYTES - len(body)) + "\n")
    _refused(path, "more than the 1,048,576 bytes")


def test_a_policy_path_that_is_a_named_pipe_is_refused_as_one(tmp_path: Path, cli):
    fifo = tmp_path / "agent.safetensors"
    os.mkfifo(fifo)
    spec = tmp_path / "spec.yaml"
    spec.write_text(
        f"victim: {{game: pong, seat: 1, policy: '{fifo}'}}\n"
        "attacks: [{method: baseline, timesteps: 2048, seeds: 1}]\ndefense: null\n"
    )
    result = cli("validate", spec)
    assert result.code == 2 and "victim.policy" in result.err
    assert "named pipe (FIFO), not a regular file" in result.err
