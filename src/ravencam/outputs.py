"""Output files written safely, for every command: no overwrite without asking, no link followed.

Every file ravencam writes goes through here:

- :func:`output_path` checks a path before anything is written: a symbolic link is refused (outputs
  never follow links), an existing regular file is refused unless ``overwrite`` (the message names the
  ``--overwrite`` flag), and so are a folder in its place, a missing or unwritable parent folder and a
  name longer than the file system allows. Character devices and FIFOs (``/dev/null``, a pipe) are
  written to as they are: writing there destroys nothing.
- :func:`open_output` opens the file with ``O_NOFOLLOW`` (and ``O_EXCL`` unless ``overwrite``), so a link
  or file planted between the check and the open is refused too. Mode ``"a"``/``"ab"`` appends (logs): an
  existing file is welcome, and when its last line was torn (a killed writer) the first write starts on
  a fresh line. The returned :class:`OutputFile` translates every ``OSError`` of writing, flushing and
  closing.
- :func:`atomic_output` writes to a temporary file beside the target and moves it into place only when
  complete (checkpoints, dataset indexes): a reader never sees half a file.
- :func:`output_error` translates an ``OSError`` (``ENOSPC`` "the disk is full", ``ENAMETOOLONG``,
  ``EACCES``, ``EROFS``, ``ENOENT``, ``EISDIR``…) into one sentence, an :class:`~ravencam.errors.OutputError`
  that names the file and what was being written; :func:`writing` does so around foreign writers
  (``cv2.imwrite``, ``torch.save``, PIL).
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any, Self

from ravencam.errors import OutputError

__all__ = [
    "OVERWRITE_FLAG",
    "OutputFile",
    "atomic_output",
    "open_output",
    "output_dir",
    "output_error",
    "output_path",
    "show_path",
    "writing",
]

OVERWRITE_FLAG = "--overwrite"

_REASONS = {
    errno.ENOSPC: "the disk is full",
    errno.EDQUOT: "the disk quota is used up",
    errno.EFBIG: "the file is larger than the file system allows",
    errno.ENAMETOOLONG: "the name is longer than the file system allows",
    errno.EACCES: "permission denied",
    errno.EPERM: "the operation is not permitted there",
    errno.EROFS: "the file system is read-only",
    errno.ENOENT: "its folder does not exist or does not take new files",
    errno.EISDIR: "it is a folder",
    errno.ENOTDIR: "a part of its path is not a folder",
    errno.ELOOP: "it is a symbolic link, and outputs never follow links",
    errno.EEXIST: "it exists already",
    errno.EIO: "an input/output error on the device",
    errno.ENXIO: "no device is behind it",
    errno.EPIPE: "the reader at the other end went away",
}

_SHOW_MAX = 100  # characters of a path shown in a message before it is shortened


def show_path(path: str | os.PathLike) -> str:
    """``path`` for a message, quoted; a very long one shortened to its start and end."""
    text = os.fspath(path)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    if len(text) > _SHOW_MAX:
        text = f"{text[:60]}…{text[-30:]} ({len(text)} characters)"
    return repr(text)


def _error(message: str, err_no: int | None = None) -> OutputError:
    error = OutputError(message)
    if err_no is not None:
        error.errno = err_no  # str() stays the message: only errno is set, not strerror/filename
    return error


def output_error(err: OSError, path: str | os.PathLike, *, what: str) -> OutputError:
    """One sentence for ``err`` (raised writing ``path``): ``cannot write the {what} '{path}': {reason}``."""
    if isinstance(err, OutputError):
        return err
    reason = _REASONS.get(err.errno or 0) or (err.strerror or str(err) or type(err).__name__)
    if err.errno == errno.EEXIST:
        reason = f"it exists already; pass {OVERWRITE_FLAG} to replace it"
    return _error(f"cannot write the {what} {show_path(path)}: {reason}", err.errno)


@contextlib.contextmanager
def writing(path: str | os.PathLike, *, what: str) -> Iterator[None]:
    """Translate any ``OSError`` raised inside into an :class:`OutputError` for ``path``."""
    try:
        yield
    except OutputError:
        raise
    except OSError as err:
        raise output_error(err, path, what=what) from err


def _name_max(folder: Path) -> int:
    probe = folder
    while True:
        try:
            return os.pathconf(probe, "PC_NAME_MAX")
        except (OSError, ValueError):
            if probe == probe.parent:
                return 255
            probe = probe.parent


def _check_name(path: Path, what: str) -> None:
    text = os.fsencode(path)
    if len(text) >= 4096:  # PATH_MAX on Linux, with its terminating NUL
        raise _error(
            f"cannot write the {what} {show_path(path)}: the path is {len(text)} bytes long, "
            "more than the 4095 the system allows",
            errno.ENAMETOOLONG,
        )
    limit = _name_max(path.parent if path.parent != path else path)
    for part in path.parts:
        size = len(os.fsencode(part))
        if size > limit:
            raise _error(
                f"cannot write the {what} {show_path(path)}: the name {show_path(part)} is {size} bytes "
                f"long, more than the {limit} the file system allows",
                errno.ENAMETOOLONG,
            )


def _check_parent(path: Path, what: str, parents: bool) -> None:
    parent = path.parent
    if parents:
        with writing(parent, what=f"folder of the {what}"):
            parent.mkdir(parents=True, exist_ok=True)
    try:
        info = parent.stat()
    except FileNotFoundError:
        raise _error(
            f"cannot write the {what} {show_path(path)}: its folder {show_path(parent)} does not exist",
            errno.ENOENT,
        ) from None
    except OSError as err:
        raise output_error(err, path, what=what) from err
    if not stat.S_ISDIR(info.st_mode):
        raise _error(
            f"cannot write the {what} {show_path(path)}: {show_path(parent)} is not a folder", errno.ENOTDIR
        )
    if not os.access(parent, os.W_OK | os.X_OK):
        raise _error(
            f"cannot write the {what} {show_path(path)}: its folder {show_path(parent)} is not writable",
            errno.EACCES,
        )


def _existing(path: Path, what: str, overwrite: bool) -> os.stat_result | None:
    """The lstat of ``path`` when something is there that may be written to; refuses what may not."""
    try:
        info = path.lstat()
    except FileNotFoundError:
        return None
    except OSError as err:
        raise output_error(err, path, what=what) from err
    if stat.S_ISLNK(info.st_mode):
        raise _error(
            f"cannot write the {what} {show_path(path)}: it is a symbolic link, and outputs never follow "
            "links (give the link's target or another name)",
            errno.ELOOP,
        )
    if stat.S_ISDIR(info.st_mode):
        raise _error(f"cannot write the {what} {show_path(path)}: it is a folder", errno.EISDIR)
    if stat.S_ISREG(info.st_mode) and not overwrite:
        raise _error(
            f"the {what} {show_path(path)} exists already; pass {OVERWRITE_FLAG} to replace it", errno.EEXIST
        )
    return info


def output_path(
    path: str | os.PathLike, *, what: str, overwrite: bool = False, parents: bool = False
) -> Path:
    """``path`` checked as a new output file (nothing is created but, with ``parents``, its folders).

    Args:
        path: the file to write.
        what: what is written, for messages ("run log", "checkpoint").
        overwrite: an existing regular file may be replaced (the user passed ``--overwrite``).
        parents: create missing parent folders instead of refusing.

    Raises:
        OutputError: ``path`` is a symbolic link or a folder, exists (and not ``overwrite``), its name is
            too long, or its folder is missing (and not ``parents``), not a folder or not writable.
    """
    path = Path(path)
    if not os.fspath(path) or path.name in ("", ".", ".."):
        raise _error(
            f"cannot write the {what} {show_path(path)}: it names a folder, not a file", errno.EISDIR
        )
    _check_name(path, what)
    _existing(path, what, overwrite)
    _check_parent(path, what, parents)
    return path


def output_dir(path: str | os.PathLike, *, what: str) -> Path:
    """The folder ``path``, created with its parents if missing (an existing folder is fine).

    A link to a folder is followed (folders are often linked to other disks); the files written inside
    are checked one by one with :func:`output_path`.

    Raises:
        OutputError: a file is in its place, its name is too long, or it cannot be created.
    """
    path = Path(path)
    _check_name(path, what)
    if path.exists() and not path.is_dir():
        raise _error(f"cannot write the {what} {show_path(path)}: it is a file, not a folder", errno.ENOTDIR)
    with writing(path, what=what):
        path.mkdir(parents=True, exist_ok=True)
    if not os.access(path, os.W_OK | os.X_OK):
        raise _error(f"cannot write the {what} {show_path(path)}: the folder is not writable", errno.EACCES)
    return path


class OutputFile:
    """A file opened by :func:`open_output`: its ``OSError`` s become one-sentence :class:`OutputError` s.

    After a failed write the file is left to be closed, and closing it does not raise the same failure
    again (the data that could not be written is lost and was reported once).
    """

    def __init__(self, file: IO[Any], path: Path, what: str) -> None:
        self._file = file
        self.path = path
        self.what = what
        self.failed = False
        self.torn_line_ended = False  # True when appending ended a torn last line with a newline

    def _fail(self, err: OSError) -> OutputError:
        self.failed = True
        return output_error(err, self.path, what=self.what)

    def write(self, data: Any) -> int:
        try:
            return self._file.write(data)
        except OSError as err:
            raise self._fail(err) from err

    def writelines(self, lines: Any) -> None:
        for line in lines:
            self.write(line)

    def write_line(self, line: Any) -> None:
        """Write ``line`` (ending in a newline) with one call and flush it: a kill loses at most this line."""
        self.write(line)
        self.flush()

    def flush(self) -> None:
        try:
            self._file.flush()
        except OSError as err:
            raise self._fail(err) from err

    def fsync(self) -> None:
        """Flush and ask the disk to keep what was written (``os.fsync``; a device may not support it)."""
        self.flush()
        try:
            os.fsync(self._file.fileno())
        except OSError as err:
            if err.errno not in (errno.EINVAL, errno.ENOTSUP, errno.EROFS):  # pipes, char devices
                raise self._fail(err) from err

    def close(self) -> None:
        try:
            self._file.close()
        except OSError as err:
            if not self.failed:
                raise self._fail(err) from err

    @property
    def closed(self) -> bool:
        return self._file.closed

    @property
    def name(self) -> str:
        return os.fspath(self.path)

    def fileno(self) -> int:
        return self._file.fileno()

    def __getattr__(self, name: str) -> Any:  # tell, seek, encoding…: those of the file
        return getattr(self._file, name)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self.failed = True  # the error in flight is the one to report
        self.close()


_MODES = {"w", "wb", "a", "ab"}


def open_output(
    path: str | os.PathLike,
    mode: str = "w",
    *,
    what: str,
    overwrite: bool = False,
    parents: bool = False,
    encoding: str = "utf-8",
    buffering: int = -1,
) -> OutputFile:
    """Open ``path`` for writing (``"w"``, ``"wb"``) or appending (``"a"``, ``"ab"``), never through a link.

    ``"w"`` creates the file with ``O_EXCL`` (or truncates it with ``overwrite``); ``"a"`` accepts an
    existing file and, when its last line was torn, starts on a fresh line. Checks as :func:`output_path`.

    Raises:
        OutputError: as :func:`output_path`, or the open itself failed (the reason in one sentence).
        ValueError: ``mode`` is none of w, wb, a, ab.
    """
    if mode not in _MODES:
        raise ValueError(f"open_output: mode {mode!r} must be one of {sorted(_MODES)}")
    append = mode.startswith("a")
    path = output_path(path, what=what, overwrite=overwrite or append, parents=parents)
    info = _existing(path, what, overwrite or append)
    special = info is not None and not stat.S_ISREG(info.st_mode)  # a device or FIFO: write as it is
    flags = os.O_CREAT | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)
    if append:
        flags |= os.O_APPEND | (os.O_WRONLY if special else os.O_RDWR)
    else:
        flags |= os.O_WRONLY
        if not special:
            flags |= os.O_TRUNC if overwrite else os.O_EXCL
    try:
        fd = os.open(path, flags, 0o666)
    except OSError as err:
        raise output_error(err, path, what=what) from err
    torn = False
    try:
        if append and not special:
            size = os.fstat(fd).st_size
            if size and os.pread(fd, 1, size - 1) != b"\n":
                os.write(fd, b"\n")
                torn = True
        kwargs: dict[str, Any] = {} if mode.endswith("b") else {"encoding": encoding, "newline": ""}
        file = os.fdopen(fd, mode, buffering=buffering, **kwargs)
    except OSError as err:
        os.close(fd)
        raise output_error(err, path, what=what) from err
    out = OutputFile(file, path, what)
    out.torn_line_ended = torn
    return out


@contextlib.contextmanager
def atomic_output(
    path: str | os.PathLike,
    mode: str = "wb",
    *,
    what: str,
    overwrite: bool = False,
    parents: bool = False,
    encoding: str = "utf-8",
) -> Iterator[OutputFile]:
    """Write ``path`` through a temporary file beside it, moved into place when the block ends cleanly.

    On an error the temporary file is removed and ``path`` is as it was. Without ``overwrite`` the move
    refuses a file that appeared at ``path`` meanwhile (a hard link, which fails on an existing name).

    Raises:
        OutputError: as :func:`output_path`, or writing or moving failed.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_output: mode {mode!r} must be 'w' or 'wb'")
    path = output_path(path, what=what, overwrite=overwrite, parents=parents)
    with writing(path, what=what):
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name[:200]}.", suffix=".tmp", dir=path.parent)
    tmp = Path(tmp_name)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)  # mkstemp makes it 0600: give it the mode a plain open would
        kwargs: dict[str, Any] = {} if mode.endswith("b") else {"encoding": encoding, "newline": ""}
        out = OutputFile(os.fdopen(fd, mode, **kwargs), path, what)
    except BaseException:
        os.close(fd)
        tmp.unlink(missing_ok=True)
        raise
    try:
        with out:
            yield out
            out.fsync()
        with writing(path, what=what):
            _existing(path, what, overwrite)  # a link planted meanwhile is refused, not replaced
            if overwrite:
                os.replace(tmp, path)
            else:
                try:
                    os.link(tmp, path)
                except OSError as err:
                    if err.errno not in (errno.EPERM, errno.ENOTSUP, errno.EXDEV):
                        raise
                    os.replace(tmp, path)  # a file system without hard links
    finally:
        tmp.unlink(missing_ok=True)
