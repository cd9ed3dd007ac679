"""MuJoCo XML from a clone the user points robustrl at, read within bounds before MuJoCo sees it.

A scene or body file of a clone of openai/multiagent-competition is data robustrl did not write.
MuJoCo's XML cannot run code, but it can make MuJoCo read other files (``include``, meshes,
height fields, textures from files), multiply the model (``replicate``, ``composite``,
``flexcomp``) and allocate or loop at will (a texture of any size, ``size memory``, solver
``iterations``). :func:`read_xml` reads a file size-capped and refuses a DOCTYPE or entity
declaration in any encoding; :func:`check_scene` then refuses what gym_compete's scenes never
use and bounds the sizes they do use, so what MuJoCo compiles is bounded by the file.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path
from xml.parsers import expat

from robustrl.errors import ArtifactError, InputFileError
from robustrl.storage import read_bounded

#: Largest XML file of a clone robustrl reads (gym_compete's are under 20 kB).
MAX_XML_BYTES = 2 * 2**20
#: Most elements in a scene (gym_compete's two-humanoid scenes have about 200).
MAX_ELEMENTS = 20_000
#: Elements that read other files or multiply the model: gym_compete's scenes use none.
REFUSED_ELEMENTS = frozenset(
    {
        "include", "replicate", "composite", "flexcomp", "flex", "mesh", "hfield", "skin",
        "model", "attach", "plugin", "extension", "instance",
    }
)  # fmt: skip
#: Largest built-in texture, in pixels (gym_compete's largest: 127 x 1,278).
MAX_TEXTURE_PIXELS = 4096 * 4096
#: Bounds of the ``size`` and ``option`` attributes that set memory and solver work.
MAX_SIZE_COUNT = 1_000_000
MAX_MEMORY_BYTES = 2**30
MAX_SOLVER_ITERATIONS = 100_000
_MEMORY = re.compile(r"\s*(\d+)\s*([KMGT]?)\s*$", re.IGNORECASE)
_UNITS = {"": 1, "K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}


class _Declaration(Exception):
    """Raised by the first pass at a DOCTYPE or an entity declaration."""


def read_xml(path: Path) -> tuple[bytes, ET.Element]:
    """A clone's XML file, size-capped and without a DOCTYPE: its bytes and its parsed tree;
    InputFileError naming the file otherwise."""
    if not path.exists():
        raise InputFileError(f"{path}: missing from the clone")
    try:  # a regular file only (a named pipe would block), at most MAX_XML_BYTES read
        text = read_bounded(path, MAX_XML_BYTES, "clone's XML file")
    except ArtifactError as exc:
        raise InputFileError(f"refused: {exc}") from None
    _refuse_declarations(text, path)
    try:
        return text, ET.fromstring(text)
    except ET.ParseError as exc:
        raise InputFileError(f"{path}: not valid XML ({exc})") from exc


def _refuse_declarations(text: bytes, path: Path) -> None:
    """InputFileError where the XML declares a DOCTYPE or an entity, in whatever encoding it is
    written (a byte search would miss a UTF-16 file's): expat reads it with handlers that stop
    at the declaration, before any entity is expanded."""

    def stop(*_: object) -> None:
        raise _Declaration

    parser = expat.ParserCreate()
    parser.StartDoctypeDeclHandler = stop
    parser.EntityDeclHandler = stop
    try:
        parser.Parse(text, True)
    except _Declaration:
        raise InputFileError(f"{path}: refused: the XML declares a DOCTYPE or entities") from None
    except expat.ExpatError as exc:
        raise InputFileError(f"{path}: not valid XML ({exc})") from exc


def _integer(element: ET.Element, name: str, path: Path, high: int) -> None:
    value = element.get(name)
    if value is None:
        return
    try:
        number = int(value.strip())
    except ValueError:
        return  # MuJoCo's own parser refuses it, naming the attribute
    if number > high:
        raise InputFileError(
            f"{path}: refused: <{element.tag} {name}={value[:20]!r}> is more than {high:,}"
        )


def check_scene(root: ET.Element, path: Path) -> None:
    """InputFileError unless the scene at ``path`` (parsed: ``root``) keeps to what gym_compete's
    scenes use, within the bounds above."""
    count = 0
    for element in root.iter():
        count += 1
        if count > MAX_ELEMENTS:
            raise InputFileError(f"{path}: refused: more than {MAX_ELEMENTS:,} elements")
        tag = element.tag if isinstance(element.tag, str) else ""
        if tag in REFUSED_ELEMENTS or (tag == "texture" and element.get("file") is not None):
            raise InputFileError(
                f"{path}: refused: <{tag}> reads other files or multiplies the model, and "
                "gym_compete's scenes use none"
            )
        if tag == "texture":
            width, height = element.get("width", "0"), element.get("height", "0")
            try:
                pixels = int(width) * int(height) * 6  # a cube texture holds six faces
            except ValueError:
                continue
            if pixels > MAX_TEXTURE_PIXELS:
                raise InputFileError(
                    f"{path}: refused: a texture of {width[:12]} x {height[:12]} pixels"
                )
        elif tag == "size":
            for name in ("njmax", "nconmax", "nstack", "nuserdata", "nkey", "nuser_body"):
                _integer(element, name, path, MAX_SIZE_COUNT)
            _memory(element, path)
        elif tag == "option":
            for name in ("iterations", "ls_iterations", "noslip_iterations", "ccd_iterations"):
                _integer(element, name, path, MAX_SOLVER_ITERATIONS)


def _memory(element: ET.Element, path: Path) -> None:
    value = element.get("memory")
    if value is None:
        return
    match = _MEMORY.match(value)
    if match is not None and int(match[1]) * _UNITS[match[2].upper()] <= MAX_MEMORY_BYTES:
        return
    if match is None and value.strip() == "-1":  # MuJoCo's default: sized from the model
        return
    raise InputFileError(
        f"{path}: refused: <size memory={value[:20]!r}> is not a size of at most 1 GiB"
    )
