"""Output that loses nothing: atomic writes, never over a file or folder the package did not make.

The rules (the README's Commands section states them for users):

- Every output is written under a temporary name beside its target and renamed into place, so
  a failed run leaves nothing behind: no half-written file, no temporary, no parent folder it
  created, and an earlier output untouched.
- A file output (``ddc bode --out``, ``ddc certify --out``) goes to a new path or replaces a
  file the package wrote (recognised by its content: :func:`png_is_ours`, :func:`svg_is_ours`,
  a certificate's own key). Any other existing file is replaced only with ``force``; a folder is
  never replaced.
- A report folder (``ddc report --out``) is new or empty, or holds an earlier report (the
  marker file :data:`MARKER`, listing what the report wrote) and nothing added since; an earlier
  report is replaced only with ``force``. Any other folder, or a file, is refused, ``force`` or not.

A refusal raises :class:`OutputError` (the ``ddc`` command: one line, exit status 2) before
anything is computed or written. A write that fails at the end (a full disk, a folder that takes
no files) raises it too; the commands print their result first, then report that output's failure.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Callable, Iterator

__all__ = ["OutputError", "OutputWriteError", "SIGNATURE", "MARKER", "check_file", "write_bytes", "write_text",
           "check_report_dir", "report_dir", "EXPORT_WRITTEN_BY", "atomic_dir", "png_is_ours", "svg_is_ours"]

#: What the package's figures carry as their creator (PNG ``Software``, SVG ``dc:creator``).
SIGNATURE = "mobile-ddc"

#: The marker file of a report folder: JSON ``{"written_by": ..., "files": [top-level names]}``.
MARKER = ".mobile-ddc-report"
_WRITTEN_BY = "mobile-ddc report"
#: The marker's ``written_by`` of a ``ddc export`` source tree (same marker file, same rules).
EXPORT_WRITTEN_BY = "mobile-ddc export"

#: Bytes of an existing file read to tell whether the package wrote it.
_HEAD_BYTES = 1 << 20


class OutputError(ValueError):
    """An output path a command will not write; the message names the path and the rule."""


class OutputWriteError(OutputError, OSError):
    """A write that failed at the end (an :class:`OSError` too: callers catching that still do)."""


def _missing_parents(path: Path) -> list[Path]:
    """The ancestors of ``path`` that do not exist, outermost first; raises if one is not a folder."""
    missing = []
    for parent in path.absolute().parents:
        if parent.is_dir():
            break
        if os.path.lexists(parent):
            raise OutputError(f"{path}: {parent} is not a directory")
        missing.append(parent)
    return missing[::-1]


def _make_parents(path: Path) -> list[Path]:
    missing = _missing_parents(path)
    for d in missing:
        d.mkdir()
    return missing


def _remove_made(made: list[Path]) -> None:
    """Remove the folders a failed run created (innermost first), if still empty."""
    for d in reversed(made):
        with contextlib.suppress(OSError):
            d.rmdir()


def _few(names: list[str], k: int = 3) -> str:
    shown = ", ".join(names[:k])
    return shown + (f" and {len(names) - k} more" if len(names) > k else "")


def png_is_ours(head: bytes) -> bool:
    """A PNG whose ``tEXt`` chunk ``Software`` is :data:`SIGNATURE` (the package's figures)."""
    if not head.startswith(b"\x89PNG\r\n\x1a\n"):
        return False
    k = 8
    while k + 8 <= len(head):
        size, kind = int.from_bytes(head[k:k + 4], "big"), head[k + 4:k + 8]
        if kind == b"tEXt" and head[k + 8:k + 8 + size] == b"Software\x00" + SIGNATURE.encode():
            return True
        if kind in (b"IDAT", b"IEND"):
            return False
        k += 12 + size
    return False


_SVG_CREATOR = re.compile(rb"<dc:creator>\s*<cc:Agent>\s*<dc:title>" + re.escape(SIGNATURE.encode()) + rb"</dc:title>")


def svg_is_ours(head: bytes) -> bool:
    """An SVG whose metadata names :data:`SIGNATURE` as its creator (the package's figures)."""
    return head.lstrip().startswith(b"<?xml") and _SVG_CREATOR.search(head[:8192]) is not None


def check_file(path: str | Path, force: bool = False, ours: Callable[[bytes], bool] | None = None) -> None:
    """Raise :class:`OutputError` unless ``path`` may be written: new, a file the package wrote
    (``ours(first bytes)`` true), or any regular file with ``force``. Never a folder."""
    path = Path(path)
    _missing_parents(path)
    if not os.path.lexists(path):
        return
    if path.is_dir():
        raise OutputError(f"{path}: is a directory; name a file")
    if not path.is_file():
        raise OutputError(f"{path}: is not a regular file")
    if ours is not None and not path.is_symlink():
        with open(path, "rb") as f:
            if ours(f.read(_HEAD_BYTES)):
                return
    if not force:
        raise OutputError(f"{path}: exists and was not written by mobile-ddc; --force replaces it")


def write_bytes(path: str | Path, data: bytes, *, force: bool = False,
                ours: Callable[[bytes], bool] | None = None) -> Path:
    """Write ``data`` to a temporary file beside ``path``, then rename it into place
    (after :func:`check_file`: refused paths raise :class:`OutputError`, nothing written)."""
    path = Path(path)
    check_file(path, force, ours)
    made: list[Path] = []
    tmp = None
    try:
        made = _make_parents(path)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o666 & ~_umask())      # mkstemp makes 0600; an output should read like any file
        os.replace(tmp, path)
    except BaseException as e:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        _remove_made(made)
        if isinstance(e, OSError):             # a full disk, a read-only or special folder: one line
            raise OutputWriteError(f"{path}: cannot write ({e.strerror or e})") from e
        raise
    return path


def write_text(path: str | Path, text: str, *, force: bool = False,
               ours: Callable[[bytes], bool] | None = None) -> Path:
    """:func:`write_bytes` of ``text`` in UTF-8."""
    return write_bytes(path, text.encode("utf-8"), force=force, ours=ours)


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def _report_files(path: Path, written_by: str = _WRITTEN_BY) -> set[str] | None:
    """The names an earlier output of ``written_by`` in ``path`` wrote (its marker's list), None if
    it is not one."""
    try:
        doc = json.loads((path / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("written_by") != written_by or not isinstance(doc.get("files"), list):
        return None
    return {str(f) for f in doc["files"]}


def check_report_dir(path: str | Path, force: bool = False, written_by: str = _WRITTEN_BY) -> None:
    """Raise :class:`OutputError` unless ``path`` may hold a new report: new or empty, or (with
    ``force``) an earlier report holding only what that report wrote. ``written_by`` names the kind
    of folder in its marker (:data:`EXPORT_WRITTEN_BY` for ``ddc export``'s source trees)."""
    path = Path(path)
    command = "ddc " + written_by.removeprefix("mobile-ddc ")
    kind = "an earlier " + written_by.removeprefix("mobile-ddc ")
    _missing_parents(path)
    if not os.path.lexists(path):
        return
    if path.is_symlink() or not path.is_dir():
        raise OutputError(f"{path}: is not a directory; name a new directory for the "
                          f"{written_by.removeprefix('mobile-ddc ')}")
    entries = sorted(p.name for p in path.iterdir())
    if not entries:
        return
    written = _report_files(path, written_by)
    if written is None:
        raise OutputError(f"{path}: a directory that {command} did not make (it holds {_few(entries)}); "
                          f"name a new directory")
    added = [e for e in entries if e != MARKER and e not in written]
    if added:
        raise OutputError(f"{path}: {kind}, but it also holds {_few(added)}, which {command} "
                          f"did not write; move them or name a new directory")
    if not force:
        raise OutputError(f"{path}: holds {kind}; --force replaces it")


@contextlib.contextmanager
def report_dir(path: str | Path, force: bool = False, written_by: str = _WRITTEN_BY) -> Iterator[Path]:
    """:func:`atomic_dir` for a report (or, ``written_by``, another marked folder): checked first
    (:func:`check_report_dir`) and again just before the swap (the folder may have changed during
    the run); the marker written last."""
    check_report_dir(path, force, written_by)
    with atomic_dir(path) as tmp:
        yield tmp
        names = sorted(p.name for p in tmp.iterdir())
        (tmp / MARKER).write_text(json.dumps({"written_by": written_by, "files": names}) + "\n", encoding="utf-8")
        check_report_dir(path, force, written_by)


@contextlib.contextmanager
def atomic_dir(path: str | Path) -> Iterator[Path]:
    """Yield a temporary directory that replaces ``path`` only if the block succeeds (no check:
    callers check first, see :func:`report_dir`)."""
    path = Path(path)
    made = _make_parents(path)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700; a report directory should read like any other
    try:
        yield tmp
        _swap(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        _remove_made(made)
        raise


def _swap(tmp: Path, path: Path) -> None:
    """Rename ``tmp`` to ``path``; an existing ``path`` is moved aside first and restored on failure."""
    old = None
    if os.path.lexists(path):
        old = path.with_name(f".{path.name}.old-{os.getpid()}")
        os.replace(path, old)
    try:
        os.replace(tmp, path)
    except BaseException:
        if old is not None:
            os.replace(old, path)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
