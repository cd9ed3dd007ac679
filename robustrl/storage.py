"""Files on disk: atomic writes, digests, tolerant reads, and storage errors that name the path.

Every file robustrl writes goes through here. A file is written under a fresh temporary name
in its own folder (``NAME.<random>.tmp``, created with ``O_CREAT | O_EXCL | O_NOFOLLOW``, so it
is always a new file and never a link or a file that was there before), flushed, and renamed over
the old one, so a killed or full-disk run leaves the previous version or a ``*.tmp`` leftover,
never a half-written file under the real name. Nothing is renamed onto a symbolic link, and an
appended log is opened with ``O_NOFOLLOW`` and must be a regular file with no other hard link: a
link planted in a run directory can never make robustrl write elsewhere (see
``docs/guide/run-directories.md``). An ``OSError`` from the filesystem (no space, read-only,
permissions) becomes a :class:`~robustrl.errors.StorageError` that names the path and what to do
(exit 2).
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import secrets
import stat
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, BinaryIO

from robustrl.errors import ArtifactError, RobustRLError, RunDirError, StorageError

TMP_SUFFIX = ".tmp"


def notice(message: str) -> None:
    """A line for people on stderr (workers share the terminal; one line each, flushed)."""
    print(message, file=sys.stderr, flush=True)


@contextmanager
def storage_errors(path: str | Path, action: str = "write") -> Iterator[None]:
    """Turn an ``OSError`` raised inside the block into a StorageError naming ``path``."""
    try:
        yield
    except StorageError:
        raise
    except OSError as exc:
        raise StorageError(exc.filename or path, exc, action) from exc


def sha256_bytes(data: bytes) -> str:
    """sha256 of ``data`` as hex."""
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: str | Path) -> str:
    """sha256 of a file's bytes as hex (read in chunks)."""
    digest = hashlib.sha256()
    with storage_errors(path, "read"), open_regular(path) as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def ensure_dir(path: str | Path) -> Path:
    """Create ``path`` and its parents; StorageError when the filesystem refuses."""
    path = Path(path)
    with storage_errors(path, "create the directory"):
        path.mkdir(parents=True, exist_ok=True)
    return path


def refuse_link(path: str | Path) -> None:
    """RunDirError naming ``path`` when it is a symbolic link (robustrl never makes one)."""
    path = Path(path)
    if path.is_symlink():
        try:
            target = f" to {os.readlink(path)!r}"
        except OSError:
            target = ""
        raise RunDirError(
            f"{path}: is a symbolic link{target}; robustrl never makes links in a run directory "
            "and never reads or writes through one; remove the link (and check who made it), "
            "then rerun"
        )


def _open_new(path: Path) -> int:
    """A new file at ``path`` opened for writing: never an existing file, never a link."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)
    return os.open(path, flags, 0o666)  # the umask applies, as for open(path, "w")


def _temp_name(path: Path) -> Path:
    return path.with_name(f"{path.name}.{secrets.token_hex(4)}{TMP_SUFFIX}")


def replace(source: str | Path, target: str | Path) -> None:
    """``os.replace(source, target)``, refused (RunDirError) when either is a symbolic link."""
    refuse_link(source)
    refuse_link(target)
    os.replace(source, target)


def write_bytes(path: str | Path, data: bytes) -> str:
    """Write ``data`` to ``path`` atomically; returns its sha256.

    The bytes go to a new temporary file in the same folder (``O_EXCL | O_NOFOLLOW``), which is
    then renamed onto ``path``; a ``path`` that is a symbolic link is refused (RunDirError).
    """
    path = Path(path)
    ensure_dir(path.parent)
    refuse_link(path)
    with storage_errors(path):
        for _ in range(16):
            tmp = _temp_name(path)
            try:
                fd = _open_new(tmp)
                break
            except FileExistsError:  # a name taken by chance (or planted): draw another
                continue
        else:
            raise OSError(errno.EEXIST, "cannot create a temporary file", str(path))
        try:
            with os.fdopen(fd, "wb") as handle:
                handle.write(data)
                handle.flush()
                os.fsync(handle.fileno())
            replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
    return sha256_bytes(data)


def write_text(path: str | Path, text: str) -> str:
    """Write UTF-8 ``text`` to ``path`` atomically; returns its sha256."""
    return write_bytes(path, text.encode("utf-8"))


def write_json(path: str | Path, data: Any) -> str:
    """Write ``data`` as indented JSON to ``path`` atomically; returns its sha256."""
    return write_text(path, json.dumps(data, indent=2) + "\n")


def append_line(path: str | Path, line: str) -> None:
    """Append one line (a JSON-lines record) to ``path``.

    The file is opened with ``O_NOFOLLOW`` and must be a regular file with no other hard link
    (RunDirError otherwise): an append never lands in a file outside the run directory.
    Appends are not atomic: a killed process may leave a partial last line, which
    :func:`read_json_lines` skips.
    """
    path = Path(path)
    flags = os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)
    with storage_errors(path):
        try:
            fd = os.open(path, flags | getattr(os, "O_NONBLOCK", 0), 0o666)
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                refuse_link(path)
            raise
        with os.fdopen(fd, "a", encoding="utf-8") as handle:
            refuse_shared(path, os.fstat(fd))
            handle.write(line.rstrip("\n") + "\n")


def refuse_shared(path: str | Path, info: os.stat_result) -> None:
    """RunDirError naming ``path`` unless ``info`` is a regular file with one hard link: a file
    robustrl changes in place (a log, the lock) must not be, or share its bytes with, another."""
    if not stat.S_ISREG(info.st_mode):
        raise RunDirError(
            f"{path}: is not a regular file; robustrl writes only its own files in a run "
            "directory; remove it, then rerun"
        )
    if info.st_nlink > 1:
        raise RunDirError(
            f"{path}: has {info.st_nlink - 1} other hard link(s); robustrl changes in place only "
            "files that are not linked elsewhere; remove it (the other links keep their bytes), "
            "then rerun"
        )


#: Largest JSON file robustrl reads (a results.json of a big audit is a few MiB).
MAX_JSON_BYTES = 64 * 2**20
#: Deepest nesting of arrays and objects in a JSON file robustrl reads (its own go to ~8).
MAX_JSON_DEPTH = 64


def open_regular(path: str | Path, what: str = "file") -> BinaryIO:
    """``path`` opened for reading, if it is a regular file: it is opened without blocking and
    checked before anything is read, so a named pipe (which would wait for a writer forever),
    a device, a socket or a directory is refused (ArtifactError naming it and what it is)."""
    path = Path(path)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags | getattr(os, "O_NOCTTY", 0))
    except FileNotFoundError as exc:
        raise ArtifactError(f"{path}: the {what} is missing") from exc
    except OSError as exc:
        raise ArtifactError(f"{path}: cannot read the {what} ({exc})") from exc
    try:
        mode = os.fstat(fd).st_mode
    except OSError as exc:
        os.close(fd)
        raise ArtifactError(f"{path}: cannot read the {what} ({exc})") from exc
    if not stat.S_ISREG(mode):
        os.close(fd)
        kind = "a directory" if stat.S_ISDIR(mode) else special_kind(mode)
        raise ArtifactError(f"{path}: the {what} is {kind}, not a regular file")
    return os.fdopen(fd, "rb")


def read_bounded(path: str | Path, limit: int, what: str = "file") -> bytes:
    """The bytes of ``path``, refused (ArtifactError naming it) beyond ``limit`` bytes.

    Reads at most ``limit + 1`` bytes, so a huge or endless file costs nothing, and only from a
    regular file: it is opened without blocking and checked before it is read, so a named pipe
    (which would wait for a writer forever), a device or a socket is refused.
    """
    path = Path(path)
    with open_regular(path, what) as handle:
        try:
            data = handle.read(limit + 1)
        except OSError as exc:
            raise ArtifactError(f"{path}: cannot read the {what} ({exc})") from exc
    if len(data) > limit:
        raise ArtifactError(
            f"{path}: the {what} is larger than robustrl reads ({limit / 2**20:,.0f} MiB)"
        )
    return data


def special_kind(mode: int) -> str:
    """What a file that is neither regular nor a directory is, for messages."""
    kinds = {
        stat.S_IFIFO: "a named pipe (FIFO)",
        stat.S_IFCHR: "a character device",
        stat.S_IFBLK: "a block device",
        stat.S_IFSOCK: "a socket",
    }
    return kinds.get(stat.S_IFMT(mode), "not a regular file")


def json_depth(value: Any) -> int:
    """How deeply arrays and objects nest in a parsed JSON value (a scalar: 0), iteratively."""
    deepest = 0
    stack = [(value, 1)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict):
            children: Any = item.values()
        elif isinstance(item, list):
            children = item
        else:
            continue
        deepest = max(deepest, depth)
        stack.extend((child, depth + 1) for child in children)
    return deepest


def parse_json(
    data: bytes | str,
    source: str | Path,
    what: str = "file",
    max_bytes: int = MAX_JSON_BYTES,
    max_depth: int = MAX_JSON_DEPTH,
    error: type[RobustRLError] = ArtifactError,
) -> Any:
    """JSON ``data`` (the contents of ``source``) parsed within bounds; ``error`` naming
    ``source`` when it is too large, too deeply nested, not UTF-8 or not JSON."""
    size = len(data)
    if size > max_bytes:
        raise error(f"{source}: the {what} is larger than robustrl reads ({max_bytes:,} bytes)")
    try:
        text = data.decode("utf-8") if isinstance(data, bytes) else data
        value = json.loads(text)
    except UnicodeDecodeError as exc:
        raise error(f"{source}: the {what} is not UTF-8 text ({exc.reason})") from exc
    except json.JSONDecodeError as exc:
        raise error(
            f"{source}: the {what} is not valid JSON (truncated or edited?): {exc.msg} at line "
            f"{exc.lineno}"
        ) from exc
    except RecursionError as exc:
        raise error(
            f"{source}: the {what} nests arrays or objects deeper than {max_depth} levels"
        ) from exc
    except ValueError as exc:  # numbers beyond int's digit limit, and the like
        raise error(f"{source}: the {what} is not valid JSON ({exc})") from exc
    if json_depth(value) > max_depth:
        raise error(f"{source}: the {what} nests arrays or objects deeper than {max_depth} levels")
    return value


def read_json(path: str | Path, what: str = "file", max_bytes: int = MAX_JSON_BYTES) -> Any:
    """Parse a JSON file within :data:`MAX_JSON_BYTES` and :data:`MAX_JSON_DEPTH`;
    ArtifactError naming it when it is missing, unreadable, too large or deep, or not JSON."""
    return parse_json(read_bounded(path, max_bytes, what), path, what, max_bytes)


def try_parse_json(
    data: bytes | str, max_bytes: int = MAX_JSON_BYTES, max_depth: int = MAX_JSON_DEPTH
) -> Any | None:
    """JSON ``data`` parsed within the same bounds as :func:`parse_json`, or None when it is
    too large, too deep, not UTF-8 or not JSON: for records read tolerantly (a torn last line,
    a lock or marker being written), where a bad one is skipped, never an error."""
    try:
        return parse_json(data, "-", max_bytes=max_bytes, max_depth=max_depth)
    except ArtifactError:
        return None


#: Largest JSON-lines file robustrl reads (a metrics log holds about 1 KiB per iteration).
MAX_JSON_LINES_BYTES = 256 * 2**20
#: Longest line of a JSON-lines file robustrl parses; longer ones are skipped.
MAX_JSON_LINE_BYTES = 1 << 20


def read_json_lines(path: str | Path) -> list[dict[str, Any]]:
    """The records of a JSON-lines file, skipping lines that do not parse (a torn last line)
    or exceed the bounds (:data:`MAX_JSON_LINE_BYTES`, :data:`MAX_JSON_DEPTH`); ArtifactError
    naming the file beyond :data:`MAX_JSON_LINES_BYTES`."""
    path = Path(path)
    try:
        data = read_bounded(path, MAX_JSON_LINES_BYTES, "JSON-lines file")
    except ArtifactError:
        if not path.exists():
            return []
        raise
    records = []
    for line in data.splitlines():
        value = try_parse_json(line, MAX_JSON_LINE_BYTES)
        if isinstance(value, dict):
            records.append(value)
    return records


def inside(root: str | Path, path: str | Path) -> Path:
    """``path`` resolved (relative paths against ``root``), refused unless it lies in ``root``.

    Symbolic links are followed, so a link inside a run directory that leads elsewhere is
    refused too.
    """
    base = Path(root).resolve()
    target = Path(path)
    target = (target if target.is_absolute() else base / target).resolve()
    if target != base and base not in target.parents:
        raise ArtifactError(
            f"{path}: lies outside the run directory {base}; robustrl reads and writes run "
            "files only inside it"
        )
    return target


def relative_to_root(root: str | Path, path: str | Path) -> str:
    """``path`` (inside ``root``) as a POSIX path relative to ``root``, for results files."""
    return inside(root, path).relative_to(Path(root).resolve()).as_posix()
