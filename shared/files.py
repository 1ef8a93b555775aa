"""Files the toolkit writes: safe names, checked destinations and atomic writes.

Three rules hold for every file a command writes (results, suites, replays,
pictures, checkpoints):

* A name taken from data (a scenario's name) becomes a file name through
  :func:`safe_name`: only letters, digits, ``.``, ``_`` and ``-``, never a
  leading dot, at most :data:`MAX_NAME` characters. ``../../etc/x`` cannot
  leave its folder and a 300-character name fits the file system's 255 bytes.
* A destination is checked before any work is done (:func:`check_file_target`,
  :func:`check_folder_target`): a file where a folder is expected, a folder
  where a file is expected, a path under a file, or a folder that cannot be
  written in is one :class:`~arl.shared.errors.ToolkitError` line naming the path.
* A file appears whole or not at all (:func:`atomic_path`, :func:`write_text`,
  :func:`write_json`): it is written under a temporary name in the same folder,
  then renamed over the target (``os.replace`` is atomic within a file system),
  so an interrupted write never leaves half a file where a good one was.

JSON written here never holds a bare ``NaN`` or ``Infinity`` (which JSON does
not define and strict readers refuse): a non-finite number is written ``null``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import secrets
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

from arl.shared.errors import ToolkitError

#: the longest file-name stem :func:`safe_name` returns (file systems allow 255 bytes a name)
MAX_NAME = 120
#: the largest text file a command reads (a suite, a config, results): far above any real one
MAX_TEXT_BYTES = 256 * 2**20
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def safe_name(text: str, max_length: int = MAX_NAME) -> str:
    """``text`` as a file-name stem that stays in its folder: ``"../../x y"`` -> ``"x_y"``.

    Characters other than letters, digits, ``.``, ``_`` and ``-`` become ``_``;
    leading dots, dashes and underscores go. A name that had to be changed or
    cut keeps 8 hex digits of its hash, so two different names never share a file.
    """
    cleaned = _UNSAFE.sub("_", str(text)).lstrip("._-")
    if cleaned == text and 0 < len(cleaned) <= max_length:
        return cleaned
    digest = hashlib.sha1(str(text).encode("utf-8", "surrogatepass")).hexdigest()[:8]
    stem = cleaned[: max_length - 9].rstrip("._-")
    return f"{stem}-{digest}" if stem else digest


def _nearest_existing(path: Path) -> Path:
    for parent in path.parents:
        if parent.exists():
            return parent
    return Path(".")


def _check_folder_writable(folder: Path, what: str, target: Path) -> None:
    """``folder`` exists; a :class:`ToolkitError` unless a file can be created in it (tried, then removed)."""
    if not folder.is_dir():
        raise ToolkitError(f"{what} {target}: {folder} is a file, not a folder; choose a path outside it")
    probe = folder / f".arl-probe-{os.getpid()}-{secrets.token_hex(4)}"
    try:
        probe.open("x").close()
        probe.unlink()
    except OSError as err:
        raise ToolkitError(f"{what} {target}: cannot write in {folder} ({err.strerror or err}); "
                           "choose a folder you can write in") from None


def check_file_target(path: str | Path, what: str = "--out", suffixes: tuple[str, ...] | None = None) -> Path:
    """``path`` if a file can be written there, else a one-line :class:`ToolkitError` naming it.

    Refused: an existing folder, something that is not a regular file
    (``/dev/null``, a socket), a read-only file, a path under a file, a folder
    that cannot be written in, and with ``suffixes`` any other file type.
    """
    text, path = str(path), Path(path)
    if text.endswith(("/", os.sep)) or path.name in ("", ".", ".."):
        raise ToolkitError(f"{what} {path} names a folder; give a file name")
    if suffixes is not None and path.suffix.lower() not in suffixes:
        raise ToolkitError(f"{what} {path}: the file must end in {', '.join(suffixes)}")
    if path.is_dir():
        raise ToolkitError(f"{what} {path} is a folder; give a file name inside it")
    if path.exists() or path.is_symlink():
        if not path.is_file():
            raise ToolkitError(f"{what} {path} exists and is not a regular file; choose another name")
        if not os.access(path, os.W_OK):
            raise ToolkitError(f"{what} {path} is read-only; choose another name or make it writable")
    _check_folder_writable(_nearest_existing(path), what, path)
    return path


def check_folder_target(path: str | Path, what: str = "--out") -> Path:
    """``path`` if it is (or can be made) a folder to write in, else a one-line :class:`ToolkitError`."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ToolkitError(f"{what} {path} is a file, not a folder; give a folder")
    _check_folder_writable(path if path.is_dir() else _nearest_existing(path), what, path)
    return path


def read_text(path: str | Path) -> str:
    """The text of ``path``, a regular UTF-8 file of at most :data:`MAX_TEXT_BYTES`.

    A :class:`ToolkitError` naming the file for a device or pipe (``/dev/zero``
    would be read forever), an oversized file or one that is not UTF-8; an
    ``OSError`` (missing, unreadable) is left for the caller to word.
    """
    path = Path(path)
    if path.exists() and not path.is_file() and not path.is_dir():
        raise ToolkitError(f"{path}: not a regular file; give a file")
    if path.is_file() and path.stat().st_size > MAX_TEXT_BYTES:
        raise ToolkitError(f"{path}: {path.stat().st_size:,} bytes, more than the {MAX_TEXT_BYTES:,} a text file "
                           "may have here")
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise ToolkitError(f"{path}: not a UTF-8 text file (byte {err.start}: {err.reason})") from None


def parse_json(text: str, source: str) -> Any:
    """``json.loads(text)``; a :class:`ToolkitError` naming ``source`` for anything JSON cannot hold here:
    bad syntax, an integer of more than 4,300 digits, nesting deeper than Python's recursion limit."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise ToolkitError(f"{source}: malformed JSON at line {err.lineno} column {err.colno}: {err.msg}") from None
    except ValueError as err:
        raise ToolkitError(f"{source}: unusable JSON ({err})") from None
    except RecursionError:
        raise ToolkitError(f"{source}: unusable JSON (nested too deeply)") from None


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` (same folder and suffix) that becomes ``path`` when the block ends.

    Write the file at the yielded path with any writer (matplotlib, Pillow,
    ffmpeg, torch); on success it is renamed over ``path`` in one step, on an
    error it is removed and ``path`` is left as it was. The folder is made if needed.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{os.getpid()}-{secrets.token_hex(4)}.tmp{path.suffix}"
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (flushed to disk before the rename); returns the path."""
    path = Path(path)
    with atomic_path(path) as tmp:
        with tmp.open("w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
    return path


def finite_json(value: Any) -> Any:
    """``value`` with every non-finite float (NaN, +-inf) replaced by None, recursively."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_json(v) for v in value]
    if hasattr(value, "item") and callable(value.item) and getattr(value, "ndim", None) == 0:
        return finite_json(value.item())   # a numpy or torch scalar
    return value


def write_json(path: str | Path, data: Any, indent: int = 1) -> Path:
    """Write ``data`` as JSON atomically; NaN and infinities become ``null`` (strict JSON)."""
    return write_text(path, json.dumps(finite_json(data), indent=indent, allow_nan=False) + "\n")
