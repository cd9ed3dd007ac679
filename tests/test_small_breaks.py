"""The smaller breaks of issue 28: each bad input is exit 2 at ``FILE:LINE:COL: field:``, and an
interrupt is exit 130 with the command that continues the run, from anywhere."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from robustrl.errors import SpecError
from robustrl.specs import ExecutorSpec

VICTIM = 'victim: {game: pong, seat: 1, policy: "zoo:pong/victim"}\n'
ATTACK = (
    "attacks: [{method: baseline, timesteps: 512, seeds: 1, eval_every: 512, eval_episodes: 4, "
    "ppo: {num_envs: 16, num_steps: 32, num_minibatches: 2, update_epochs: 1}}]\n"
    "defense: null\n"
)


def no_traceback(err: str) -> None:
    assert "Traceback" not in err and "this is a bug" not in err, err


def write(folder: Path, text: str, name: str = "spec.yaml") -> Path:
    path = folder / name
    path.write_text(text)
    return path


# -- YAML keys are names ------------------------------------------------------------------------


@pytest.mark.parametrize("key", ["on", "yes", "off", "null", "1", "2024-01-01"])
def test_a_key_yaml_would_read_as_a_value_is_reported_at_its_line_by_name(cli, tmp_path, key):
    spec = write(tmp_path, f"{VICTIM}{key}: 1\n")
    result = cli("validate", spec)
    assert result.code == 2, result.err
    assert f"{spec}:2:1: {key}: unknown key '{key}'" in result.err
    assert "Keys should be strings" not in result.err and "[1]" not in result.err
    no_traceback(result.err)


def test_a_nested_on_key_is_named_with_its_path(cli, tmp_path):
    spec = write(tmp_path, f"{VICTIM}evaluation:\n  episodes: 4\n  on: true\n")
    result = cli("validate", spec)
    assert result.code == 2, result.err
    assert f"{spec}:4:3: evaluation.on: unknown key 'on'" in result.err


def test_only_keys_are_kept_as_text_values_are_read_as_yaml_reads_them():
    import yaml

    from robustrl.specio import _StrictLoader

    loaded = yaml.load("on: on\n1: 1\n'yes': ~\n", Loader=_StrictLoader)
    assert loaded == {"on": True, "1": 1, "yes": None}


# -- games render headless ----------------------------------------------------------------------

BOARD = "pettingzoo.classic.tictactoe_v3:env"


def board_spec(folder: Path, mode: str) -> Path:
    """A valid spec on tic-tac-toe but for its render mode."""
    return write(
        folder,
        "victim:\n"
        f"  game: {{id: '{BOARD}', trust: true, kwargs: {{render_mode: {mode}}}}}\n"
        "  seat: 1\n  policy: random\ndefense: null\n",
        f"{mode}.yaml",
    )


@pytest.mark.parametrize("mode", ["human", "ansi"])
def test_a_board_game_asked_to_render_for_a_person_is_a_field_error(cli, tmp_path, mode):
    pytest.importorskip("pettingzoo.classic")
    spec = board_spec(tmp_path, mode)
    run = tmp_path / "run"
    for args in (["validate", spec, "--trust"], ["attack", spec, "--out", run, "--trust"]):
        result = cli(*args)
        assert result.code == 2, result.err
        assert f"{spec}:2:" in result.err, result.err
        assert f"victim.game.kwargs.render_mode: '{mode}' would render for a person" in result.err
        assert "XDG_RUNTIME_DIR" not in result.err
        no_traceback(result.err)
    assert not run.exists()
    result = cli("validate", board_spec(tmp_path, "rgb_array"), "--trust")
    assert result.code == 0, result.err


def test_a_game_on_the_command_line_with_a_window_is_refused_naming_the_field(cli):
    pytest.importorskip("pettingzoo.classic")
    game = f'{{"id": "{BOARD}", "kwargs": {{"render_mode": "human"}}}}'
    result = cli("evaluate", "--game", game, "--policy", "random", "--trust")
    assert result.code == 2, result.err
    assert "render_mode: 'human' would render for a person" in result.err
    assert "XDG_RUNTIME_DIR" not in result.err
    no_traceback(result.err)


# -- Ray addresses -----------------------------------------------------------------------------


def test_a_ray_address_that_is_not_one_is_refused_at_validate_escaped(cli, tmp_path):
    spec = write(
        tmp_path, VICTIM + 'executor: {kind: ray, address: "garbage::99999\\n; rm -rf /"}\n'
    )
    for args in (["validate", spec], ["attack", spec, "--out", tmp_path / "run"]):
        result = cli(*args)
        assert result.code == 2, result.err
        assert f"{spec}:2:" in result.err and "executor.address: not a Ray address" in result.err
        assert "'garbage::99999\\n; rm -rf /'" in result.err, "the newline is shown escaped"
        assert "\n; rm -rf /" not in result.err
        no_traceback(result.err)
    assert not (tmp_path / "run").exists()


def test_a_ray_address_with_terminal_escapes_is_printed_inert(cli, tmp_path):
    spec = write(tmp_path, VICTIM + 'executor: {kind: ray, address: "\\e[2J\\rhost:1"}\n')
    result = cli("validate", spec)
    assert result.code == 2, result.err
    assert "\x1b" not in result.err and "\r" not in result.err
    assert "\\x1b[2J\\rhost:1" in result.err


@pytest.mark.parametrize(
    "address", ["auto", "local", "10.0.0.7:6379", "ray://head-node.example:10001", "[::1]:6379"]
)
def test_real_ray_addresses_are_accepted(address):
    assert ExecutorSpec(kind="ray", address=address).address == address


@pytest.mark.parametrize("address", ["head:0", "head:65536", "head", "ray://:1", "a b:1", "h:1/x"])
def test_malformed_ray_addresses_are_refused(address):
    with pytest.raises(ValueError, match="not a Ray address"):
        ExecutorSpec(kind="ray", address=address)


# -- CPUs per job against the local machine ------------------------------------------------------


def test_cpus_per_job_above_the_local_cores_is_refused_at_preflight(cli, tmp_path, monkeypatch):
    import robustrl.audit.executors

    monkeypatch.setattr(robustrl.audit.executors, "default_workers", lambda: 2)
    spec = write(tmp_path, VICTIM + ATTACK + "executor: {kind: ray, cpus_per_job: 3}\n")
    start = time.monotonic()
    for args in (["validate", spec], ["attack", spec, "--out", tmp_path / "run"]):
        result = cli(*args)
        assert result.code == 2, result.err
        assert f"{spec}:4:" in result.err, result.err
        assert "executor.cpus_per_job: a job asks for 3 CPUs but the local Ray cluster" in (
            result.err
        )
        assert "has 2 (the CPU cores this process may use)" in result.err
        no_traceback(result.err)
    assert time.monotonic() - start < 60, "refused before Ray is started"
    assert not (tmp_path / "run").exists()


def test_cpus_per_job_against_the_workers_asked_for(monkeypatch):
    import robustrl.audit.executors
    from robustrl.audit.preflight import check_executor

    monkeypatch.setattr(robustrl.audit.executors, "default_workers", lambda: 2)
    check_executor(ExecutorSpec(kind="ray", cpus_per_job=2))
    check_executor(ExecutorSpec(kind="ray", address="10.0.0.7:6379", cpus_per_job=64))
    check_executor(ExecutorSpec(kind="local", workers=1))
    with pytest.raises(SpecError, match=r"has 4 \(executor.workers\)"):
        check_executor(ExecutorSpec(kind="ray", workers=4, cpus_per_job=5))


# -- interrupts ---------------------------------------------------------------------------------

SLEEPY_GAME = '''"""Rock-paper-scissors whose step() blocks on its 300th call, after saying so."""
import os
import time

from pettingzoo.classic import rps_v2

CALLS = [0]


def parallel_env(**kwargs):
    env = rps_v2.parallel_env(**kwargs)
    step = env.step

    def slow_step(actions):
        CALLS[0] += 1
        if CALLS[0] == 300:
            with open(os.environ["SLEEPY_MARKER"], "w") as handle:
                handle.write(str(os.getpid()))
            time.sleep(120)
        return step(actions)

    env.step = slow_step
    return env
'''


def env_with(*paths: Path, **extra: str) -> dict[str, str]:
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", **extra)
    env["PYTHONPATH"] = os.pathsep.join([*map(str, paths), env.get("PYTHONPATH", "")])
    return env


@pytest.mark.slow
def test_sigint_inside_an_external_envs_step_is_an_interrupt_not_a_game_fault(tmp_path):
    pytest.importorskip("pettingzoo.classic")
    (tmp_path / "sleepy_rps.py").write_text(SLEEPY_GAME)
    spec = write(
        tmp_path,
        "victim: {game: {id: 'sleepy_rps:parallel_env', trust: true}, seat: 0, policy: random}\n"
        "attacks: [{method: baseline, timesteps: 2048, seeds: 1, eval_every: 100000, "
        "eval_episodes: 10, ppo: {num_envs: 8, num_steps: 64}}]\n"
        "defense: null\nevaluation: {episodes: 20, heldout_regulars: [random]}\n"
        "executor: {workers: 1}\n",
    )
    run, marker = tmp_path / "run", tmp_path / "in-step"
    command = [sys.executable, "-m", "robustrl", "attack", str(spec), "--out", str(run), "--trust"]
    process = subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env_with(tmp_path, SLEEPY_MARKER=str(marker)),
        start_new_session=True,
    )
    deadline = time.monotonic() + 120
    while not marker.exists():
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, "the game's step() was never reached"
        time.sleep(0.1)
    assert marker.read_text() == str(process.pid), "the game steps in the command's process"
    os.killpg(process.pid, signal.SIGINT)  # Ctrl-C, while step() sleeps
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    assert "interrupted by SIGINT during stage attacks" in err
    assert f"continue with: robustrl attack {spec} --out {run} --trust --resume" in err
    assert "raised" not in err and "external game" not in err, "not a fault of the game"
    no_traceback(err)


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_sigint_while_the_command_line_is_still_importing_is_exit_130_without_traceback(tmp_path):
    """``-X importtime`` prints a line as each import ends: once ``robustrl`` itself is in,
    the next line means ``robustrl.__main__`` is importing the command line; Ctrl-C then."""
    spec = write(tmp_path, VICTIM)
    process = subprocess.Popen(
        [sys.executable, "-X", "importtime", "-m", "robustrl", "validate", str(spec)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env_with(),
        start_new_session=True,
        # As a terminal starts it: a test run launched in the background (`cmd &`, nohup) has
        # SIGINT ignored, and a child inherits that, so Python would never raise on Ctrl-C.
        preexec_fn=_default_sigint,
    )
    assert process.stderr is not None
    seen_package = False
    for line in process.stderr:
        if seen_package:
            os.killpg(process.pid, signal.SIGINT)
            break
        seen_package = line.rstrip().endswith("| robustrl")
    assert seen_package, "the robustrl package was never imported"
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    assert "robustrl: interrupted" in err
    no_traceback(err)
    assert "KeyboardInterrupt" not in err
