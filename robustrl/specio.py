"""Reading spec files: YAML with positions, validation, and messages that say what to fix.

A problem is reported as ``FILE:LINE:COLUMN: FIELD.PATH: what is wrong``, one line each, so that
editors and terminals can jump to it. YAML is read strictly: duplicate keys are errors, and
floats in exponent form (``3e-4``, ``1e6``) are numbers, as in YAML 1.2, not strings.
"""

from __future__ import annotations

import difflib
import re
import types
import typing
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError

from robustrl.errors import InputFileError, SpecError
from robustrl.profiles import PROFILES, apply_profile
from robustrl.specs import AuditSpec, PolicyRef, Profile

Loc = tuple[int | str, ...]


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that rejects duplicate keys and reads 1e6 and 3e-4 as floats."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, yaml.Node] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    "while reading a mapping",
                    node.start_mark,
                    f"duplicate key {key!r} (first given on line {seen[key].start_mark.line + 1})",
                    key_node.start_mark,
                )
            seen[key] = key_node
        return super().construct_mapping(node, deep=deep)


_StrictLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def read_yaml(path: str | Path) -> tuple[Any, yaml.Node | None]:
    """Read a YAML file strictly; returns the data and its node tree (for positions).

    Raises InputFileError for a missing or unreadable file and SpecError for malformed YAML.
    """
    path = Path(path)
    if not path.exists():
        raise InputFileError(f"{path}: file not found")
    if path.is_dir():
        raise InputFileError(f"{path}: is a directory, expected a YAML spec file")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(f"{path}: cannot read the file ({exc})") from exc
    try:
        node = yaml.compose(text, Loader=_StrictLoader)
        data = yaml.load(text, Loader=_StrictLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark else str(path)
        problem = exc.problem or exc.context or "cannot parse"
        raise SpecError(f"{where}: malformed YAML: {problem}", file=path) from exc
    except yaml.YAMLError as exc:
        raise SpecError(f"{path}: malformed YAML: {exc}", file=path) from exc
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


_NAMED_FIELD = re.compile(r"^([A-Za-z_]\w*(?:\[\d+\]|\.[A-Za-z_]\w*)+): (.*)$", re.S)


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
    """The spec model at ``loc`` below ``root``, skipping list indices and dict keys."""
    model: type[BaseModel] | None = root
    for part in loc:
        if model is None:
            return None
        if isinstance(part, int) or part not in model.model_fields:
            continue
        candidates = list(_unwrap(model.model_fields[part].annotation))
        model = candidates[0] if candidates else None
    return model


def _describe(error: dict[str, Any], root: type[BaseModel]) -> tuple[Loc, str]:
    """The field path and a human message of one pydantic error."""
    loc: Loc = tuple(error["loc"])
    kind = error["type"]
    if kind == "extra_forbidden":
        key = str(loc[-1])
        parent = _model_at(root, loc[:-1])
        allowed = sorted(parent.model_fields) if parent else []
        hint = difflib.get_close_matches(key, allowed, n=1)
        message = f"unknown key {key!r}"
        if hint:
            message += f" (did you mean {hint[0]!r}?)"
        elif allowed:
            message += f" (allowed: {', '.join(allowed)})"
        return loc, message
    if kind == "missing":
        return loc, "required field is missing"
    message = error["msg"].removeprefix("Value error, ").removeprefix("Assertion failed, ")
    # A model-level check may name the field it is about: "attacks[0].explainer: ...".
    named = _NAMED_FIELD.match(message) if kind == "value_error" else None
    if named:
        return loc + parse_loc(named.group(1)), named.group(2)
    value = error.get("input")
    if kind != "value_error" and not isinstance(value, (dict, list)) and value is not None:
        message += f" (got {value!r})"
    return loc, message


def validation_problems(
    exc: ValidationError,
    *,
    file: str | Path | None = None,
    node: yaml.Node | None = None,
    root: type[BaseModel] = AuditSpec,
    prefix: Loc = (),
) -> list[str]:
    """One ``FILE:LINE:COL: field.path: message`` line per validation error."""
    problems: list[str] = []
    for error in exc.errors(include_url=False):
        loc, message = _describe(error, root)
        loc = prefix + loc
        where = str(file) if file is not None else "<spec>"
        at_key = error["type"] == "extra_forbidden"
        mark = locate(node, loc, key=at_key) if node is not None else None
        if mark is not None:
            where += f":{mark.line + 1}:{mark.column + 1}"
        problems.append(f"{where}: {format_loc(loc)}: {message}")
    return problems


def iter_policy_refs(spec: AuditSpec) -> Iterator[tuple[Loc, PolicyRef]]:
    """Every policy reference in an audit, with its field path."""
    yield ("victim", "policy"), spec.victim.policy
    if spec.defense is not None:
        for i, ref in enumerate(spec.defense.regulars or []):
            yield ("defense", "regulars", i), ref
    for i, ref in enumerate(spec.evaluation.heldout_regulars or []):
        yield ("evaluation", "heldout_regulars", i), ref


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
) -> AuditSpec:
    """Validate an audit mapping (as read from YAML) under a profile; raises SpecError.

    ``profile`` overrides the file's own ``profile:``; relative policy paths resolve against
    ``base_dir``.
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
    context = {"base_dir": Path(base_dir) if base_dir is not None else None}
    try:
        return AuditSpec.model_validate(data, context=context)
    except ValidationError as exc:
        raise SpecError(validation_problems(exc, file=source, node=node), file=source) from exc


def load_spec(
    path: str | Path, *, profile: Profile | None = None, check_files: bool = True
) -> AuditSpec:
    """Read, validate and return the audit spec in a YAML file.

    The file may be a whole audit or only a ``victim:`` section; what it leaves out comes from
    the profile (its own ``profile:`` field, or ``profile`` here, which wins). Relative policy
    paths are resolved against the file's folder and, with ``check_files``, must exist.

    Raises :class:`~robustrl.errors.InputFileError` or :class:`~robustrl.errors.SpecError`.
    """
    path = Path(path)
    data, node = read_yaml(path)
    spec = parse_spec(data, source=str(path), base_dir=path.parent, profile=profile, node=node)
    if check_files:
        _check_policy_files(spec, str(path), node)
    return spec
