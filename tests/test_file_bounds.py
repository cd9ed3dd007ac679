"""Bounds on every file format robustrl reads: no file can make it allocate or loop without
limit, and a malformed one is exit 2 naming the file (never exit 1, never a traceback).

The zip bomb, the huge card and the deep JSON each exit 2 within 10 s with bounded memory; a
detector's hand-edited threshold is refused; a ``validate`` batch reports every file.
"""

from __future__ import annotations

import io
import json
import math
import resource
import shutil
import struct
import time
import zlib
from pathlib import Path

import pytest
import torch

from robustrl.detection.monitor import Monitor
from robustrl.errors import InputFileError
from robustrl.games import make
from robustrl.policies.io import load_policy
from robustrl.policies.zoo import get_agent

#: What a bound test may take: the issue's 10 s, and memory far below the file's claims.
SECONDS = 10
MAX_RSS_GROWTH = 300 * 2**20


def sb3_weights(obs: int = 13, action: int = 2, hidden: int = 8) -> dict[str, torch.Tensor]:
    """A state_dict shaped like an SB3 MlpPolicy's (one hidden layer), with zero weights."""
    weights = {}
    for tower in ("policy_net", "value_net"):
        weights[f"mlp_extractor.{tower}.0.weight"] = torch.zeros(hidden, obs)
        weights[f"mlp_extractor.{tower}.0.bias"] = torch.zeros(hidden)
    weights["action_net.weight"] = torch.zeros(action, hidden)
    weights["action_net.bias"] = torch.zeros(action)
    weights["value_net.weight"] = torch.zeros(1, hidden)
    weights["value_net.bias"] = torch.zeros(1)
    weights["log_std"] = torch.zeros(action)
    return weights


def torch_bytes(obj: object) -> bytes:
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    return buffer.getvalue()


def raw_zip(members: list[tuple[str, bytes, int, int, int]]) -> bytes:
    """A zip of deflated members given as (name, raw deflate stream, declared inflated size,
    crc32, method): headers say whatever they are told to."""
    body, central = b"", b""
    for name, stream, size, crc, method in members:
        encoded = name.encode()
        offset = len(body)
        fields = (20, 0, method, 0, 0, crc, len(stream), size, len(encoded), 0)
        body += struct.pack("<IHHHHHIIIHH", 0x04034B50, *fields) + encoded + stream
        central += (
            struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, 20, *fields, 0, 0, 0, 0, offset) + encoded
        )
    end = struct.pack(
        "<IHHHHIIH", 0x06054B50, 0, 0, len(members), len(members), len(central), len(body), 0
    )
    return body + central + end


def deflated(data: bytes) -> bytes:
    compressor = zlib.compressobj(6, zlib.DEFLATED, -15)
    return compressor.compress(data) + compressor.flush()


def zeros_stream(gib: int) -> bytes:
    """A raw deflate stream of ``gib`` GiB of zeros, built in milliseconds: a fully flushed
    block of 16 MiB of zeros, repeated (each such block stands alone)."""
    compressor = zlib.compressobj(9, zlib.DEFLATED, -15)
    block = compressor.compress(bytes(16 << 20)) + compressor.flush(zlib.Z_FULL_FLUSH)
    return block * (64 * gib) + compressor.flush(zlib.Z_FINISH)


def sb3_zip(path: Path, data: bytes = b"{}", weights: bytes | None = None) -> Path:
    """An SB3-shaped zip holding ``data`` and ``policy.pth`` (deflated, honest headers)."""
    weights = torch_bytes(sb3_weights()) if weights is None else weights
    members = [
        (name, deflated(content), len(content), zlib.crc32(content), 8)
        for name, content in (("data", data), ("policy.pth", weights))
    ]
    path.write_bytes(raw_zip(members))
    return path


class Bounded:
    """Asserts the block took under SECONDS and grew the process's peak memory by less than
    MAX_RSS_GROWTH."""

    def __enter__(self) -> Bounded:
        self.start = time.perf_counter()
        self.rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
        return self

    def __exit__(self, *exc: object) -> None:
        elapsed = time.perf_counter() - self.start
        grown = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 - self.rss
        assert elapsed < SECONDS, f"took {elapsed:.1f} s"
        assert grown < MAX_RSS_GROWTH, f"peak memory grew by {grown / 2**20:.0f} MiB"


def validate_one(cli, tmp_path: Path, policy: str) -> tuple[int, str]:
    spec = tmp_path / "audit.yaml"
    spec.write_text(f"victim: {{game: pong, seat: 0, policy: '{policy}'}}\ndefense: null\n")
    result = cli("validate", spec)
    assert "Traceback" not in result.err and "internal error" not in result.err, result.err
    return result.code, result.err


# -- SB3 zips ---------------------------------------------------------------------------------


def test_a_plain_sb3_shaped_zip_loads(tmp_path: Path):
    with make("pong", num_envs=1) as game:
        loaded = load_policy(f"sb3:{sb3_zip(tmp_path / 'a.zip')}", game, 0)
    assert loaded.module is not None and list(loaded.module.arch.hidden_sizes) == [8]


@pytest.mark.parametrize("lies", [False, True])
def test_a_zip_bomb_exits_2_quickly_with_bounded_memory(cli, tmp_path: Path, lies: bool):
    """A 2 GiB ``data`` member: declared honestly (refused by its header), or declared as
    1 KiB (read until the bound, never beyond)."""
    stream = zeros_stream(2)
    declared = 1024 if lies else 2 * 2**30
    weights = torch_bytes(sb3_weights())
    path = tmp_path / "bomb.zip"
    path.write_bytes(
        raw_zip(
            [
                ("data", stream, declared, 0, 8),
                ("policy.pth", deflated(weights), len(weights), zlib.crc32(weights), 8),
            ]
        )
    )
    with Bounded():
        code, err = validate_one(cli, tmp_path, f"sb3:{path}")
    assert code == 2 and str(path) in err and "'data'" in err, err


@pytest.mark.parametrize("data", [b"[1,2]", b"null", b"[" * 100_000, b"\xff\xfe", b'"x"'])
def test_malformed_sb3_data_exits_2_naming_the_file(cli, tmp_path: Path, data: bytes):
    path = sb3_zip(tmp_path / "a.zip", data=data)
    with Bounded():
        code, err = validate_one(cli, tmp_path, f"sb3:{path}")
    assert code == 2 and str(path) in err and "data" in err, err


def test_expanded_sb3_tensors_cannot_ask_for_a_huge_network(cli, tmp_path: Path):
    """A saved tensor's shape need not match its stored bytes: one element expanded to
    100,000 x 100,000 would build a 40 GB network."""
    weights = sb3_weights()
    weights["mlp_extractor.policy_net.0.weight"] = torch.zeros(1, 1).expand(100_000, 100_000)
    path = sb3_zip(tmp_path / "a.zip", weights=torch_bytes(weights))
    with Bounded():
        code, err = validate_one(cli, tmp_path, f"sb3:{path}")
    assert code == 2 and str(path) in err and "parameters" in err, err


# -- policy cards ------------------------------------------------------------------------------


def planted_card(tmp_path: Path, edit) -> Path:
    weights = get_agent("pong/victim").weights
    shutil.copy(weights, tmp_path / "victim.safetensors")
    card = json.loads(weights.with_suffix(".json").read_text())
    edit(card)
    (tmp_path / "victim.json").write_text(json.dumps(card))
    return tmp_path / "victim.safetensors"


@pytest.mark.parametrize(
    ("field", "edit"),
    [
        ("architecture.obs_dim", lambda c: c["architecture"].update(obs_dim=2**40)),
        ("architecture.hidden_sizes", lambda c: c["architecture"].update(hidden_sizes=[16384] * 8)),
        ("architecture.hidden_sizes[0]", lambda c: c["architecture"].update(hidden_sizes=[2**31])),
        ("architecture.action.n", lambda c: c["architecture"]["action"].update(n=2**40)),
        ("observation_shape[0]", lambda c: c.update(observation_shape=[2**40])),
        ("architecture", lambda c: c["architecture"].update(obs_dim=10**7, hidden_sizes=[4096])),
    ],
)
def test_a_huge_card_exits_2_quickly_naming_the_card_and_field(cli, tmp_path, field, edit):
    path = planted_card(tmp_path, edit)
    with Bounded():
        code, err = validate_one(cli, tmp_path, str(path))
    assert code == 2 and "victim.json" in err and f"{field}:" in err, err


def test_a_deep_card_exits_2(cli, tmp_path: Path):
    path = tmp_path / "victim.safetensors"
    shutil.copy(get_agent("pong/victim").weights, path)
    (tmp_path / "victim.json").write_text("[" * 200_000)
    with Bounded():
        code, err = validate_one(cli, tmp_path, str(path))
    assert code == 2 and "victim.json" in err and "deeper" in err, err


# -- detector files ---------------------------------------------------------------------------


def _monitor_copy(detector_dir: Path, tmp_path: Path, edit=None, text: str | None = None):
    folder = tmp_path / "monitor"
    shutil.copytree(detector_dir, folder)
    if text is not None:
        (folder / "detector.json").write_text(text)
    if edit is not None:
        meta = json.loads((folder / "detector.json").read_text())
        edit(meta)
        (folder / "detector.json").write_text(json.dumps(meta))
    return folder


def test_a_deep_detector_json_exits_2(cli, detector_dir: Path, tmp_path: Path):
    folder = _monitor_copy(detector_dir, tmp_path, text="[" * 200_000)
    with pytest.raises(InputFileError, match="deeper than 64"):
        Monitor.load(folder)
    spec = tmp_path / "stealth.yaml"
    spec.write_text(
        "victim: {game: pong, seat: 1, policy: zoo:pong/victim}\n"
        f"attacks: [{{method: baseline, detection_penalty: {{monitor: {folder}}}}}]\n"
        "defense: null\n"
    )
    with Bounded():
        result = cli("validate", spec)
    assert result.code == 2 and "detector.json" in result.err and "Traceback" not in result.err


def _set_h(value: float):
    return lambda meta: meta["thresholds"].update(h=value)


def _double_h(meta: dict) -> None:
    meta["thresholds"]["h"] *= 2


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (_set_h(1e300), "thresholds.h: Input should be less than or equal to"),
        (_set_h(-1.0), "thresholds.h: Input should be greater than or equal to 0"),
        (lambda m: m["thresholds"].update(fpr=2.0), "thresholds.fpr"),
        (lambda m: m["thresholds"].update(mu="0"), "thresholds.mu"),
        (lambda m: m["model"]["info"].update(components=10**9), "model.info.components"),
        (lambda m: m.update(extra=1), "extra: Extra inputs are not permitted"),
        (_double_h, "thresholds: does not match"),
        (lambda m: m["cusum"].update(calibration="opponents"), "cusum: does not match"),
        (lambda m: m["model"]["info"].update(covariance="diag"), "model: does not match"),
        (lambda m: m.pop("sections_sha256"), "sections_sha256: Field required"),
    ],
)
def test_edited_decision_fields_are_refused(detector_dir, tmp_path, edit, message):
    folder = _monitor_copy(detector_dir, tmp_path, edit)
    with pytest.raises(InputFileError, match="detector.json: " + message.replace(".", r"\.")):
        Monitor.load(folder)


def _set(section: str | None, key: str, value: object):
    def edit(meta: dict) -> None:
        (meta[section] if section else meta)[key] = value

    return edit


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (_set("thresholds", "h", float("nan")), "thresholds.h: Input should be a finite number"),
        (_set("thresholds", "mu", -math.inf), "thresholds.mu: Input should be a finite number"),
        (_set("thresholds", "kappa", -1.0), "thresholds.kappa: Input should be greater than or"),
        (_set("thresholds", "fpr", float("nan")), "thresholds.fpr: Input should be a finite"),
        (_set("standardization", "std_floor", 0.0), "standardization.std_floor: Input should be"),
        (_set(None, "obs_dim", -3), "obs_dim: Input should be greater than or equal to 1"),
        (_set("game", "bad", float("nan")), "game: holds NaN or infinity"),
        (_set("game", "kwargs", {"x": float("inf")}), "game: holds NaN or infinity"),
        (lambda m: m["model"]["info"].update(fit_steps=-1), "model.info.fit_steps: Input should"),
        (lambda m: m["arrays"].update(x=[-1]), r"arrays.x\[0\]: Input should be greater"),
        (lambda m: m["features"]["blocks"][0].__setitem__(1, 0), r"features.blocks\[0\]\[1\]"),
    ],
)
def test_implausible_decision_values_are_refused(detector_dir, tmp_path, edit, message):
    """Non-finite, negative or out-of-range values are refused by field, before the digests
    are compared (which would catch them too, unless the forger recomputed the digests)."""
    folder = _monitor_copy(detector_dir, tmp_path, edit)
    with pytest.raises(InputFileError, match="detector.json: " + message.replace(".", r"\.")):
        Monitor.load(folder)


def test_a_forged_file_with_recomputed_digests_still_meets_the_bounds(detector_dir, tmp_path):
    """Digests stop hand edits; bounds stop a forger who recomputes them: h of 1e300 with
    fresh digests is still refused."""
    from robustrl.detection.files import with_digests

    def forge(meta: dict) -> None:
        meta["thresholds"]["h"] = 1e300
        meta.update(with_digests({k: v for k, v in meta.items() if k != "sections_sha256"}))

    folder = _monitor_copy(detector_dir, tmp_path, forge)
    with pytest.raises(InputFileError, match=r"thresholds\.h: Input should be less than"):
        Monitor.load(folder)


def test_an_infinite_threshold_is_refused(detector_dir: Path, tmp_path: Path):
    folder = _monitor_copy(detector_dir, tmp_path, text=None)
    path = folder / "detector.json"
    path.write_text(path.read_text().replace('"h": ', '"h": Infinity, "was": ', 1))
    with pytest.raises(InputFileError, match="thresholds"):
        Monitor.load(folder)


# -- batches ------------------------------------------------------------------------------------


def test_validate_reports_every_file_of_a_batch(cli, tmp_path: Path):
    good = tmp_path / "good.yaml"
    good.write_text("victim: {game: pong, seat: 1, policy: zoo:pong/victim}\ndefense: null\n")
    bad_zip = sb3_zip(tmp_path / "a.zip", data=b"[" * 100_000)
    zipped = tmp_path / "zipped.yaml"
    zipped.write_text(f"victim: {{game: pong, seat: 0, policy: 'sb3:{bad_zip}'}}\ndefense: null\n")
    deep = tmp_path / "deep.yaml"
    deep.write_text("[" * 100_000)
    result = cli("validate", zipped, deep, good, "--json")
    assert result.code == 2, result.err
    files = result.json()["files"]
    assert [f["path"] for f in files] == [str(zipped), str(deep), str(good)]
    assert [f["ok"] for f in files] == [False, False, True]
    assert str(bad_zip) in files[0]["problems"][0]
    assert "Traceback" not in result.err


def test_bounded_json_reads_name_the_file(tmp_path: Path):
    from robustrl.errors import ArtifactError
    from robustrl.storage import read_json

    path = tmp_path / "result.json"
    for text, message in (
        ("[" * 200_000, "deeper than 64"),
        ("[" * 65 + "]" * 65, "deeper than 64"),
        ("1" * 5_000, "not valid JSON"),
        ('{"a": 1', "not valid JSON"),
    ):
        path.write_text(text)
        with pytest.raises(ArtifactError, match=str(path)) as caught:
            read_json(path, "job result")
        assert message in str(caught.value)
    path.write_text("[" * 64 + "]" * 64)
    assert read_json(path) is not None
    with pytest.raises(ArtifactError, match="larger than robustrl reads"):
        read_json(path, max_bytes=16)


# -- networks read off SB3 tensors, tolerant reads, checkpoints -------------------------------


def test_a_deep_sb3_network_is_refused_like_a_card(cli, tmp_path: Path):
    """Forty 1-wide layers hold few parameters but are deeper than any spec may ask."""
    weights = sb3_weights(hidden=1)
    for tower in ("policy_net", "value_net"):
        for i in range(1, 40):
            weights[f"mlp_extractor.{tower}.{2 * i}.weight"] = torch.zeros(1, 1)
            weights[f"mlp_extractor.{tower}.{2 * i}.bias"] = torch.zeros(1)
    path = sb3_zip(tmp_path / "a.zip", weights=torch_bytes(weights))
    code, err = validate_one(cli, tmp_path, f"sb3:{path}")
    assert code == 2 and str(path) in err and "architecture.hidden_sizes" in err, err


def test_a_card_deeper_than_a_spec_is_refused(cli, tmp_path: Path):
    path = planted_card(tmp_path, lambda c: c["architecture"].update(hidden_sizes=[4] * 17))
    code, err = validate_one(cli, tmp_path, str(path))
    assert code == 2 and "victim.json" in err and "architecture.hidden_sizes:" in err, err


def test_tolerant_reads_skip_deep_or_huge_records(tmp_path: Path):
    """Metric logs, run markers and lock records are read tolerantly: a record nested beyond
    the JSON bounds is skipped like a torn line, never a RecursionError."""
    from robustrl.audit.progress import _last_line
    from robustrl.audit.rundir import MARKER, read_marker
    from robustrl.storage import read_json_lines, try_parse_json

    log = tmp_path / "metrics.jsonl"
    log.write_text('{"iteration": 1}\n' + "[" * 200_000 + "\n" + '{"a": ' * 100 + "1" + "}" * 100)
    assert read_json_lines(log) == [{"iteration": 1}]
    assert _last_line(log) is None  # its last 4 KiB hold only the two over-deep lines
    (tmp_path / MARKER).write_text("[" * 200_000)
    assert read_marker(tmp_path) == {}
    (tmp_path / MARKER).write_text("{}" + " " * (1 << 17))
    assert read_marker(tmp_path) == {}
    assert try_parse_json("[" * 65 + "]" * 65) is None and try_parse_json("[[]]") == [[]]


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("last_metrics", "[" * 200_000),
        ("last_metrics", "[1, 2]"),
        ("last_metrics", 5),
        ("elapsed", '{"wall_s": "x", "seconds": {}}'),
        ("elapsed", "{" * 10),
    ],
)
def test_a_checkpoint_with_bad_records_is_not_used(tmp_path: Path, key: str, value: object):
    """A checkpoint verifies by its own digest, so a crafted one verifies: its JSON records are
    parsed within bounds and checked, and a bad one is passed over (training restarts)."""
    from robustrl.rl.ppo import _check_records, _json_record

    with pytest.raises(ValueError, match=key):
        _check_records({key: value})
    _check_records({"last_metrics": "{}", "elapsed": '{"wall_s": 1.5, "seconds": {}}'})
    assert _json_record({key: "null"}, key) is None
    assert _json_record({key: '{"a": 1}'}, key) == {"a": 1}


def test_an_oversized_checkpoint_is_passed_over_unread(tmp_path: Path, monkeypatch):
    from robustrl.rl import checkpoint

    path = tmp_path / "checkpoint.pt"
    path.write_bytes(checkpoint.encode({"iteration": 1}))
    assert checkpoint.load(path) == {"iteration": 1}
    monkeypatch.setattr(checkpoint, "MAX_CHECKPOINT_BYTES", 64)
    said: list[str] = []
    assert checkpoint.load(path, log=said.append) is None
    assert "larger than robustrl reads" in said[0] and str(path) in said[0]


@pytest.mark.parametrize("kind", ["fifo", "device", "directory"])
def test_a_bounded_read_refuses_what_is_not_a_regular_file_without_blocking(
    tmp_path, kind, raised_within
):
    """A run directory's job record replaced by a named pipe used to block ``report`` and
    ``--resume`` forever in open(); a device or a directory is refused the same way."""
    import os

    from robustrl.errors import ArtifactError
    from robustrl.storage import read_json

    path = tmp_path / "job.json"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "device":
        path = Path("/dev/zero")
    else:
        path.mkdir()
    raised = raised_within(lambda: read_json(path, "job record"), path)
    assert isinstance(raised, ArtifactError)
    expected = {"fifo": "a named pipe (FIFO)", "device": "a character device"}
    assert expected.get(kind, "a directory") in str(raised) and str(path) in str(raised)
