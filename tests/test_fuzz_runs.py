"""Property test of a finished run's files: with any field of any JSON file changed or removed,
or any file cut short or a byte flipped, ``robustrl report`` builds the report or refuses with
exit 2 naming what fails verification (never exit 1). Derandomized, so CI runs the same
examples every time."""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_fuzz_inputs import _mutate
from test_integrity import tiny_audit

from robustrl.cli import main

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("finished")
    run = folder / "run"
    assert main(["audit", str(tiny_audit(folder)), "--out", str(run)]) == 0
    return run


@settings(
    max_examples=40,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(data=st.data())
def test_a_damaged_file_of_a_finished_run_is_reported_or_refused_with_exit_2(finished, data):
    files = sorted(p for p in finished.rglob("*") if p.is_file() and p.suffix != ".lock")
    with tempfile.TemporaryDirectory() as folder:
        run = Path(folder) / "run"
        shutil.copytree(finished, run, ignore=shutil.ignore_patterns("*.lock"))
        chosen = data.draw(st.sampled_from(files))
        target = run / chosen.relative_to(finished)
        raw = target.read_bytes()
        how = data.draw(st.sampled_from(["field", "cut", "flip"]))
        if how == "field" and target.suffix == ".json":
            damaged = json.dumps(_mutate(json.loads(raw), data, 1)).encode()
        elif how == "flip" and raw:
            flipped = bytearray(raw)
            flipped[data.draw(st.integers(0, len(raw) - 1))] ^= 1 << data.draw(st.integers(0, 7))
            damaged = bytes(flipped)
        else:
            damaged = raw[: data.draw(st.integers(0, max(0, len(raw) - 1)))]
        target.write_bytes(damaged)
        err = io.StringIO()
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
            code = main(["report", str(run)])
    assert code in (0, 2), (str(chosen.relative_to(finished)), how, err.getvalue()[-800:])
    assert "Traceback" not in err.getvalue()
