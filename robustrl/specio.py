"""Reading spec files: YAML with positions, validation, and messages that say what to fix.

A problem is reported as ``FILE:LINE:COLUMN: FIELD.PATH: what is wrong``, one line each, so that
editors and terminals can jump to it. YAML is read strictly: duplicate keys are errors, and
floats in exponent form (``3e-4``, ``1e6``) are numbers, as in YAML 1.2, not strings.

A spec file is read defensively, because it may come from anyone: only a regular file is opened
(never a FIFO, a device or a socket), at most 1 MiB of it, and its YAML event stream is checked
before anything is built from it: at most 64 levels of nesting, 20,000 nodes, and 100,000 nodes
once aliases are expanded (so that a "billion laughs" file is refused, not expanded). At most 50
problems are listed, then a count of the rest.
"""

from __future__ import annotations

import difflib
import os
import re
import stat
import types
import typing
from collections import OrderedDict
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError
from pydantic_core import ErrorDetails

from robustrl.errors import InputFileError, SpecError
from robustrl.profiles import PROFILES, apply_profile
from robustrl.specs import (
    ATTACK_TAGS,
    SLICES_TAGS,
    TRUST_CONTEXT_KEY,
    AuditSpec,
    PolicyRef,
    Profile,
)
from robustrl.storage import special_kind

Loc = tuple[int | str, ...]

#: Largest spec file robustrl reads.
MAX_SPEC_BYTES = 1 << 20
#: Deepest nesting of mappings and sequences in a spec file.
MAX_DEPTH = 64
#: Most YAML nodes (scalars, mappings, sequences, aliases) in a spec file.
MAX_NODES = 20_000
#: Most nodes once every alias is replaced by what it names.
MAX_EXPANDED_NODES = 100_000
#: Most problems listed for one file; the rest are counted.
MAX_PROBLEMS = 50

# libyaml parses a 1 MiB file some 30 times faster than the pure-Python parser.
_BaseLoader: type[yaml.SafeLoader] = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


#: Tags YAML 1.1 gives plain scalars that look like something else than text: ``on``, ``no``
#: and ``yes`` (booleans), ``~`` (null), ``1`` (an integer), ``2024-01-01`` (a date).
_NOT_TEXT_TAGS = frozenset(
    f"tag:yaml.org,2002:{name}" for name in ("bool", "null", "int", "float", "timestamp")
)


def _text_keys(node: yaml.MappingNode) -> None:
    """Keys of a spec mapping are names, always text: a plain key that YAML 1.1 would read as a
    boolean, a number, null or a date (``on: 1`` is ``True: 1`` there) is kept as written, so
    that it is checked, and reported at its own line, as the name it is."""
    for i, (key, value) in enumerate(node.value):
        if isinstance(key, yaml.ScalarNode) and not key.style and key.tag in _NOT_TEXT_TAGS:
            text = yaml.ScalarNode("tag:yaml.org,2002:str", key.value, key.start_mark, key.end_mark)
            node.value[i] = (text, value)


class _StrictLoader(_BaseLoader):
    """SafeLoader that rejects duplicate keys and reads 1e6 and 3e-4 as floats."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        _text_keys(node)
        seen: dict[Any, yaml.Node] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            try:
                first = seen.get(key)
            except TypeError:
                raise yaml.constructor.ConstructorError(
                    "while reading a mapping",
                    node.start_mark,
                    "found a key that is a mapping or a list; keys must be plain values",
                    key_node.start_mark,
                ) from None
            if first is not None:
                raise yaml.constructor.ConstructorError(
                    "while reading a mapping",
                    node.start_mark,
                    f"duplicate key {key!r} (first given on line {first.start_mark.line + 1})",
                    key_node.start_mark,
                )
            seen[key] = key_node
        return super().construct_mapping(node, deep=deep)

    def construct_object(self, node: yaml.Node, deep: bool = False) -> Any:
        # Values such as a 5,000-digit integer or the date 2024-13-45 raise ValueError in the
        # constructors; report them at their node.
        try:
            return super().construct_object(node, deep=deep)
        except (ValueError, OverflowError) as exc:
            raise yaml.constructor.ConstructorError(
                None, None, f"cannot read this value ({exc})", node.start_mark
            ) from None


_StrictLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def _not_a_file(path: Path, mode: int) -> InputFileError:
    kind = special_kind(mode)
    if stat.S_ISDIR(mode):
        return InputFileError(f"{path}: is a directory, expected a YAML spec file")
    return InputFileError(f"{path}: is {kind}, not a regular file; expected a YAML spec file")


def _too_big(path: Path, size: int) -> InputFileError:
    return InputFileError(
        f"{path}: the file has {size:,} bytes, more than the {MAX_SPEC_BYTES:,} bytes (1 MiB) "
        "a spec file may have"
    )


def _read_text(path: Path) -> str:
    """The text of a regular file of at most MAX_SPEC_BYTES; nothing else is opened."""
    try:
        info = os.stat(path)  # follows symbolic links
    except (FileNotFoundError, NotADirectoryError):
        raise InputFileError(f"{path}: file not found") from None
    except (OSError, ValueError) as exc:
        raise InputFileError(f"{path}: cannot read the file ({exc})") from None
    if not stat.S_ISREG(info.st_mode):
        raise _not_a_file(path, info.st_mode)
    if info.st_size > MAX_SPEC_BYTES:
        raise _too_big(path, info.st_size)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        fd = os.open(path, flags | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read the file ({exc.strerror or exc})") from None
    try:
        opened = os.fstat(fd)  # the path may have been replaced since the stat above
        if not stat.S_ISREG(opened.st_mode):
            raise _not_a_file(path, opened.st_mode)
        chunks, size = [], 0
        while size <= MAX_SPEC_BYTES:  # the file may grow after the stat
            chunk = os.read(fd, MAX_SPEC_BYTES + 1 - size)
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read the file ({exc.strerror or exc})") from None
    finally:
        os.close(fd)
    if size > MAX_SPEC_BYTES:
        raise _too_big(path, size)
    try:
        return b"".join(chunks).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputFileError(f"{path}: cannot read the file (not UTF-8: {exc})") from None


def _at(path: Path, mark: Any) -> str:
    return f"{path}:{mark.line + 1}:{mark.column + 1}" if mark is not None else str(path)


def _check_events(text: str, path: Path) -> None:
    """Refuse deep nesting, too many nodes, and alias bombs, from the event stream alone.

    The event stream is produced iteratively and lazily, so a refusal comes as soon as a limit is
    passed, before any node tree is built. Each collection's size counts its nodes with aliases
    expanded; the size of an anchored node is remembered, so an alias costs one lookup.
    """
    nodes = 0
    open_sizes: list[int] = []  # expanded sizes of the collections being read
    open_anchors: list[str | None] = []
    sizes: dict[str, int] = {}  # expanded size of each anchored node

    def add(size: int, mark: Any) -> None:
        if open_sizes:
            open_sizes[-1] += size
        total = sum(open_sizes) if open_sizes else size
        if total > MAX_EXPANDED_NODES:
            raise SpecError(
                f"{_at(path, mark)}: the document has more than {MAX_EXPANDED_NODES:,} nodes "
                "once its aliases (*name) are expanded; a spec needs far fewer",
                file=path,
            )

    for event in yaml.parse(text, Loader=_StrictLoader):
        if isinstance(event, (yaml.StreamStartEvent, yaml.StreamEndEvent)):
            continue
        if isinstance(event, (yaml.DocumentStartEvent, yaml.DocumentEndEvent)):
            continue
        if isinstance(event, yaml.CollectionEndEvent):
            size, anchor = open_sizes.pop(), open_anchors.pop()
            if anchor is not None:
                sizes[anchor] = size
            add(size, event.start_mark)
            continue
        nodes += 1
        if nodes > MAX_NODES:
            raise SpecError(
                f"{_at(path, event.start_mark)}: the file has more than {MAX_NODES:,} YAML nodes "
                "(values, mappings, lists); a spec needs far fewer",
                file=path,
            )
        if isinstance(event, yaml.CollectionStartEvent):
            if len(open_sizes) >= MAX_DEPTH:
                raise SpecError(
                    f"{_at(path, event.start_mark)}: mappings and lists are nested more than "
                    f"{MAX_DEPTH} levels deep; a spec needs far fewer",
                    file=path,
                )
            open_sizes.append(1)
            open_anchors.append(event.anchor)
        elif isinstance(event, yaml.AliasEvent):
            if event.anchor in open_anchors:
                raise SpecError(
                    f"{_at(path, event.start_mark)}: the alias *{event.anchor} refers to a node "
                    "that contains it; recursive structures are not allowed",
                    file=path,
                )
            add(sizes.get(event.anchor, 1), event.start_mark)  # undefined: compose says so
        else:  # a scalar
            if event.anchor is not None:
                sizes[event.anchor] = 1
            add(1, event.start_mark)


def _yaml_error(path: Path, text: str, exc: yaml.YAMLError) -> SpecError:
    if isinstance(exc, yaml.reader.ReaderError):  # a character YAML does not allow
        position = exc.position if isinstance(exc.position, int) else 0
        line = text.count("\n", 0, position) + 1
        column = position - (text.rfind("\n", 0, position) + 1) + 1
        character = exc.character if isinstance(exc.character, str) else chr(exc.character)
        return SpecError(
            f"{path}:{line}:{column}: malformed YAML: unacceptable character "
            f"#x{ord(character):04x}: {exc.reason}",
            file=path,
        )
    if not isinstance(exc, yaml.MarkedYAMLError):
        return SpecError(f"{path}: malformed YAML: {' '.join(str(exc).split())}", file=path)
    mark = exc.problem_mark or exc.context_mark
    problem = exc.problem or exc.context or "cannot parse"
    if "maximum nesting depth" in problem:  # libyaml's own limit, met before ours in flow style
        return SpecError(
            f"{_at(path, mark)}: mappings and lists are nested more than {MAX_DEPTH} levels "
            "deep; a spec needs far fewer",
            file=path,
        )
    index = getattr(mark, "index", None)
    if isinstance(index, int) and 0 <= index < len(text) and text[index] == "\t":
        problem += " (a tab: YAML indents with spaces)"
    return SpecError(f"{_at(path, mark)}: malformed YAML: {problem}", file=path)


def read_yaml(path: str | Path) -> tuple[Any, yaml.Node | None]:
    """Read a YAML file strictly; returns the data and its node tree (for positions).

    Raises InputFileError for a missing or unreadable file, or one that is not a regular file or
    is over 1 MiB, and SpecError for malformed YAML or YAML over the limits of nesting and size.
    """
    path = Path(path)
    text = _read_text(path)
    try:
        _check_events(text, path)
        node = yaml.compose(text, Loader=_StrictLoader)
        data = None if node is None else _StrictLoader("").construct_document(node)
    except yaml.YAMLError as exc:
        raise _yaml_error(path, text, exc) from exc
    return data, node


def format_loc(loc: Loc) -> str:
    """``('attacks', 1, 'norm')`` -> ``attacks[1].norm``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out or "(top level)"


_NAMED_FIELD = re.compile(r"^([A-Za-z_]\w*(?:\[\d+\]|\.[A-Za-z_]\w*)*): (.*)$", re.S)


def parse_loc(path: str) -> Loc:
    """``attacks[1].norm`` -> ``('attacks', 1, 'norm')``; the inverse of :func:`format_loc`."""
    return tuple(int(p) if p.isdigit() else p for p in re.findall(r"[A-Za-z_]\w*|\d+", path))


def locate(node: yaml.Node | None, loc: Loc, *, key: bool = False) -> yaml.Mark | None:
    """The position of the deepest YAML node along ``loc`` (the parent where a key is missing).

    With ``key``, the position of the last key itself rather than of its value.
    """
    mark = node.start_mark if node is not None else None
    for depth, part in enumerate(loc):
        if isinstance(node, yaml.MappingNode):
            pair = next(
                (kv for kv in node.value if getattr(kv[0], "value", None) == str(part)), None
            )
            if pair is not None and key and depth == len(loc) - 1:
                return pair[0].start_mark
            child = pair[1] if pair is not None else None
        elif (
            isinstance(node, yaml.SequenceNode) and isinstance(part, int) and part < len(node.value)
        ):
            child = node.value[part]
        else:
            child = None
        if child is None:
            break
        node, mark = child, child.start_mark
    return mark


def _unwrap(annotation: Any) -> Iterator[Any]:
    """The model classes an annotation may hold (through Optional, list, dict, unions)."""
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        yield from _unwrap(typing.get_args(annotation)[0])
        return
    if origin is None:
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            yield annotation
        return
    if origin is dict:
        yield from _unwrap(typing.get_args(annotation)[1])
        return
    if origin in (list, tuple, typing.Union, types.UnionType):
        for arg in typing.get_args(annotation):
            yield from _unwrap(arg)


def _model_at(root: type[BaseModel], loc: Loc) -> type[BaseModel] | None:
    """The spec model at ``loc`` below ``root``, skipping list indices and dict keys.

    In a tagged union (an attack), the tag in ``loc`` picks the member (its ``method``).
    """
    model: type[BaseModel] | None = root
    candidates: list[type[BaseModel]] = []
    for part in loc:
        if model is None:
            return None
        tagged = [c for c in candidates if _tag_of(c) == part]
        if tagged:
            model = tagged[0]
            continue
        if isinstance(part, int) or part not in model.model_fields:
            continue
        candidates = list(_unwrap(model.model_fields[part].annotation))
        model = candidates[0] if candidates else None
    return model


def _tag_of(model: type[BaseModel]) -> Any:
    field = model.model_fields.get("method")
    return field.default if field is not None else None


def _short(value: Any, limit: int = 60) -> str:
    """``repr(value)``, cut to ``limit`` characters."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


#: How pydantic names the member of a plain union in an error location (``list[int]``,
#: ``literal['auto','robustrl']``, ``function-after[...]``): never a key of a spec file.
_UNION_MEMBER = re.compile(r"[a-z][a-z-]*\[.*\]")


def _error_loc(loc: Loc) -> Loc:
    """A pydantic error location without the tags of unions (``obs_slices``' forms, an
    attack's method, a member of a plain union): ``attacks[0].guided.norm`` is
    ``attacks[0].norm`` in the file, ``observation.list[int][0]`` is ``observation[0]``."""
    return tuple(
        part
        for i, part in enumerate(loc)
        if not (i > 0 and loc[i - 1] == "obs_slices" and part in SLICES_TAGS)
        and not (i > 1 and loc[i - 2] == "attacks" and part in ATTACK_TAGS)
        and not (i > 0 and isinstance(part, str) and _UNION_MEMBER.fullmatch(part))
    )


#: The error type of an attack whose ``method`` names no attack (see ``specs.AttackSpec``).
_BAD_TAG = "unknown_attack_method"


def _describe(error: ErrorDetails, root: type[BaseModel]) -> tuple[Loc, str]:
    """The field path and a human message of one pydantic error."""
    raw: Loc = tuple(error["loc"])
    loc: Loc = _error_loc(raw)
    kind = error["type"]
    if kind == "extra_forbidden":
        key = str(loc[-1])
        parent = _model_at(root, raw[:-1])
        allowed = sorted(parent.model_fields) if parent else []
        hint = difflib.get_close_matches(key, allowed, n=1) if len(key) <= 100 else []
        message = f"unknown key {_short(key)}"
        if hint:
            message += f" (did you mean {hint[0]!r}?)"
        elif allowed:
            message += f" (allowed: {', '.join(allowed)})"
        return loc, message
    if kind == "missing":
        return loc, "required field is missing"
    message = error["msg"].removeprefix("Value error, ").removeprefix("Assertion failed, ")
    # A model-level check may name the field it is about: "attacks[0].explainer: ...", or
    # "seeds: ..." for one of the model's own fields.
    named = _NAMED_FIELD.match(message) if kind in ("value_error", _BAD_TAG) else None
    value = error.get("input")
    if named:
        path = parse_loc(named.group(1))
        model = _model_at(root, raw)
        if len(path) > 1 or (model is not None and path[0] in model.model_fields):
            if kind == _BAD_TAG and isinstance(value, dict):  # the method that is not known
                return loc + path, f"{named.group(2)} (got {_short(value.get('method'))})"
            return loc + path, named.group(2)
    if kind != "value_error" and not isinstance(value, (dict, list)) and value is not None:
        message += f" (got {_short(value)})"
    return loc, message


def validation_problems(
    exc: ValidationError,
    *,
    file: str | Path | None = None,
    node: yaml.Node | None = None,
    root: type[BaseModel] = AuditSpec,
    prefix: Loc = (),
) -> list[str]:
    """One ``FILE:LINE:COL: field.path: message`` line per validation error.

    At most :data:`MAX_PROBLEMS` lines, then one that counts the rest.
    """
    problems: list[str] = []
    errors = exc.errors(include_url=False)
    source = str(file) if file is not None else "<spec>"
    for error in errors[:MAX_PROBLEMS]:
        loc, message = _describe(error, root)
        loc = prefix + loc
        where = source
        at_key = error["type"] == "extra_forbidden"
        mark = locate(node, loc, key=at_key) if node is not None else None
        if mark is not None:
            where += f":{mark.line + 1}:{mark.column + 1}"
        problems.append(f"{where}: {format_loc(loc)}: {message}")
    if len(errors) > MAX_PROBLEMS:
        problems.append(f"{source}: ... and {len(errors) - MAX_PROBLEMS:,} more problems")
    return problems


def iter_policy_refs(spec: AuditSpec) -> Iterator[tuple[Loc, PolicyRef]]:
    """Every policy reference in an audit, with its field path."""
    yield ("victim", "policy"), spec.victim.policy
    if spec.defense is not None:
        for i, ref in enumerate(spec.defense.regulars or []):
            yield ("defense", "regulars", i), ref
        for i, ref in enumerate(spec.defense.guard_regulars or []):
            yield ("defense", "guard_regulars", i), ref
    for i, ref in enumerate(spec.evaluation.heldout_regulars or []):
        yield ("evaluation", "heldout_regulars", i), ref
    if spec.detection is not None:
        for i, ref in enumerate(spec.detection.normal or []):
            yield ("detection", "normal", i), ref
        for i, ref in enumerate(spec.detection.adversaries or []):
            yield ("detection", "adversaries", i), ref


def _check_policy_files(spec: AuditSpec, file: str, node: yaml.Node | None) -> None:
    problems = []
    for loc, ref in iter_policy_refs(spec):
        path = ref.path
        if path is None:
            continue
        problem = None
        if not path.exists():
            problem = f"policy file not found: {path}"
        elif path.is_dir():
            problem = f"policy path is a directory, expected a file: {path}"
        elif not path.is_file():  # a named pipe would block its reader
            problem = (
                f"policy path is {special_kind(path.stat().st_mode)}, not a regular file: {path}"
            )
        if problem:
            mark = locate(node, loc)
            where = f"{file}:{mark.line + 1}:{mark.column + 1}" if mark else file
            problems.append(f"{where}: {format_loc(loc)}: {problem}")
    if problems:
        raise SpecError(problems, file=file)


def parse_spec(
    data: Any,
    *,
    source: str = "<spec>",
    base_dir: str | Path | None = None,
    profile: Profile | None = None,
    node: yaml.Node | None = None,
    trust: bool = False,
) -> AuditSpec:
    """Validate an audit mapping (as read from YAML) under a profile; raises SpecError.

    ``profile`` overrides the file's own ``profile:``; relative policy paths resolve against
    ``base_dir``. With ``trust`` (the command line's ``--trust``), every external game and every
    code-running policy (``python:``, pickle) is trusted: ``trust: true`` is written into its data,
    so the returned spec, dumped and validated again, stays trusted without the flag. Without it,
    each of them needs its own ``trust: true``; nothing is imported either way.
    """
    if data is None:
        raise SpecError(f"{source}: the file is empty; a spec needs at least a 'victim:' section")
    if not isinstance(data, dict):
        raise SpecError(
            f"{source}: expected a mapping with a 'victim:' section at the top level, "
            f"got {type(data).__name__}"
        )
    if "victim" not in data and {"game", "policy"} <= set(data):
        raise SpecError(
            f"{source}: this looks like a victim spec; put its keys under a 'victim:' section"
        )
    data = dict(data)
    if profile is not None:
        data["profile"] = profile
    chosen = data.get("profile", "quick")
    if chosen in PROFILES:
        data = apply_profile(data, chosen)
    context = {
        "base_dir": Path(base_dir) if base_dir is not None else None,
        TRUST_CONTEXT_KEY: bool(trust),
    }
    try:
        spec = AuditSpec.model_validate(data, context=context)
    except ValidationError as exc:
        raise SpecError(validation_problems(exc, file=source, node=node), file=source) from exc
    victim = spec.victim
    if victim.game.chance_free and "deterministic" not in victim.model_fields_set:
        # A game without chance: a deterministic victim would make every evaluation one game.
        spec = spec.model_copy(
            update={"victim": victim.model_copy(update={"deterministic": False})}
        )
    _remember(spec, source, node)
    return spec


#: The source file and node tree of recently parsed specs, for :func:`positioned`.
_SOURCES: OrderedDict[int, tuple[AuditSpec, str, yaml.Node | None]] = OrderedDict()
_SOURCES_KEPT = 16


def _remember(spec: AuditSpec, source: str, node: yaml.Node | None) -> None:
    _SOURCES[id(spec)] = (spec, source, node)  # holding the spec keeps its id unique
    _SOURCES.move_to_end(id(spec))
    while len(_SOURCES) > _SOURCES_KEPT:
        _SOURCES.popitem(last=False)


def _position(problem: str, source: str, node: yaml.Node | None) -> str:
    """``field.path: message`` -> ``FILE:LINE:COL: field.path: message`` (else unchanged)."""
    if problem.startswith(source):
        return problem
    named = _NAMED_FIELD.match(problem)
    if named is None:
        return problem
    loc = parse_loc(named.group(1))
    if not loc or loc[0] not in AuditSpec.model_fields:
        return problem
    mark = locate(node, loc) if node is not None else None
    where = f"{source}:{mark.line + 1}:{mark.column + 1}" if mark is not None else source
    return f"{where}: {problem}"


@contextmanager
def positioned(spec: AuditSpec) -> Iterator[None]:
    """Give the SpecErrors raised inside it the file, line and column of the fields they name.

    Checks that run after validation (the victim loads, the pools fit, the budgets fit) report
    problems as ``field.path: message``; for a spec returned by :func:`load_spec` or
    :func:`parse_spec`, this turns them into ``FILE:LINE:COL: field.path: message``.
    Other errors, and specs of unknown origin, pass through unchanged.
    """
    try:
        yield
    except SpecError as exc:
        known = _SOURCES.get(id(spec))
        if known is None or known[0] is not spec:
            raise
        _, source, node = known
        problems = [_position(problem, source, node) for problem in exc.problems]
        if problems == exc.problems:
            raise
        raise SpecError(problems, file=exc.file or source) from exc


def load_spec(
    path: str | Path,
    *,
    profile: Profile | None = None,
    check_files: bool = True,
    trust: bool = False,
) -> AuditSpec:
    """Read, validate and return the audit spec in a YAML file.

    The file may be a whole audit or only a ``victim:`` section; what it leaves out comes from
    the profile (its own ``profile:`` field, or ``profile`` here, which wins). Relative policy
    paths are resolved against the file's folder and, with ``check_files``, must exist.
    ``trust`` trusts every external game and code-running policy in it (see :func:`parse_spec`).

    Raises :class:`~robustrl.errors.InputFileError` or :class:`~robustrl.errors.SpecError`.
    """
    path = Path(path)
    data, node = read_yaml(path)
    spec = parse_spec(
        data, source=str(path), base_dir=path.parent, profile=profile, node=node, trust=trust
    )
    if check_files:
        _check_policy_files(spec, str(path), node)
    return spec
