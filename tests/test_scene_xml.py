"""A clone's MuJoCo XML is read within bounds: no DOCTYPE in any encoding, nothing that makes
MuJoCo read other files or multiply the model, bounded textures, memory and solver work. Each
refusal is exit 2 naming the file; the clone's own scenes pass."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from robustrl import games
from robustrl.errors import GameError, InputFileError
from robustrl.games.gym_compete import ASSETS
from robustrl.games.scene_xml import read_xml

CLONE = Path(__file__).resolve().parents[1].parent / "shared/reference/multiagent-competition"
pytestmark = pytest.mark.skipif(
    not (CLONE / ASSETS).is_dir(), reason=f"no clone of openai/multiagent-competition at {CLONE}"
)
SCENE = "world_body.humanoid_body.humanoid_body.xml"
YSNP = "gym_compete/you_shall_not_pass"


def _clone(tmp_path: Path, edit=None, encoding: str | None = None) -> Path:
    """A copy of the clone's assets with the You Shall Not Pass scene edited."""
    clone = tmp_path / "clone"
    shutil.copytree(CLONE / ASSETS, clone / ASSETS)
    scene = clone / ASSETS / SCENE
    text = scene.read_text(encoding="utf-8")
    if edit is not None:
        text = edit(text)
    scene.write_bytes(text.encode(encoding) if encoding else text.encode("utf-8"))
    return clone


def _build(clone: Path):
    return games.make({"id": YSNP, "kwargs": {"source": str(clone), "nthread": 1}}, num_envs=1)


def _inside_root(tag: str):
    return lambda text: text.replace("<worldbody>", f"{tag}<worldbody>", 1)


def _inside(tag: str):
    return lambda text: text.replace("<worldbody>", f"<worldbody>{tag}", 1)


@pytest.mark.parametrize(
    ("edit", "named"),
    [
        (_inside('<include file="/etc/hostname"/>'), "<include>"),
        (_inside('<replicate count="1000"><geom size="1"/></replicate>'), "<replicate>"),
        (
            lambda t: t.replace("<asset>", '<asset><hfield name="h" nrow="99999" ncol="99999" '
                                'size="1 1 1 1"/>', 1),
            "<hfield>",
        ),
        (
            lambda t: t.replace("<asset>", '<asset><texture name="big" builtin="flat" '
                                'type="2d" width="100000" height="100000"/>', 1),
            "100000 x 100000",
        ),
        (_inside_root('<size memory="100G"/>'), "memory"),
        (lambda t: t.replace('iterations="1000"', 'iterations="1000000000"', 1), "iterations"),
    ],
)  # fmt: skip
def test_a_scene_that_reads_files_or_grows_without_bound_is_refused(tmp_path, edit, named):
    clone = _clone(tmp_path, edit)
    with pytest.raises(GameError, match="refused") as caught:
        _build(clone)
    assert named in str(caught.value) and SCENE in str(caught.value)


def test_a_doctype_is_refused_in_any_encoding(tmp_path):
    declare = '<!DOCTYPE mujoco [<!ENTITY e "x">]>'
    for encoding in ("utf-8", "utf-16"):
        folder = tmp_path / encoding
        clone = _clone(
            folder,
            lambda t: t.replace("<mujoco", f"{declare}<mujoco", 1),
            encoding=encoding,
        )
        if encoding == "utf-16":  # a search of the bytes would not find it
            assert b"<!DOCTYPE" not in (clone / ASSETS / SCENE).read_bytes()
        with pytest.raises(InputFileError, match="DOCTYPE"):
            read_xml(clone / ASSETS / SCENE)
        with pytest.raises(GameError, match="DOCTYPE"):
            _build(clone)


def test_a_scene_over_the_size_cap_is_refused_unread(tmp_path):
    clone = _clone(tmp_path, lambda t: t + " " * (3 * 2**20))
    with pytest.raises(GameError, match="larger than robustrl reads"):
        _build(clone)


def test_the_clones_own_scenes_build(tmp_path):
    game = _build(_clone(tmp_path))
    assert game.num_envs == 1
    game.close()


def test_validate_names_the_game_and_exits_2(tmp_path, cli):
    clone = _clone(tmp_path, _inside('<include file="/etc/hostname"/>'))
    spec = tmp_path / "spec.yaml"
    spec.write_text(
        f"victim: {{game: {{id: {YSNP}, kwargs: {{source: '{clone}', nthread: 1}}}}, seat: 1, "
        "policy: random}\nattacks: [{method: baseline, timesteps: 2048, seeds: 1}]\n"
        "defense: null\n"
    )
    result = cli("validate", spec)
    assert result.code == 2 and "victim.game" in result.err and "<include>" in result.err
