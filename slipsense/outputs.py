"""Every file a slipsense command writes goes through here, so that none is ever lost.

- An output that is one of the command's inputs (the same file, by inode), or a folder, is
  refused before anything is written.
- A regular file (or a new one) is written beside its target and renamed over it only after the
  write completed and reached the disk (fsync); on any failure the temporary file is removed and
  the old file is untouched. A symlink is followed: its target is replaced, the link stays.
- A fifo, a character device or a socket is written through in place (`--out /dev/stdout`).
- `output_set` writes several files as one set: each goes to a temporary name, and they are
  renamed into place only once every one of them is complete.
- `-` is the standard output (`is_stdout`): written through, never closed.

Errors are `OutputError` (a ValueError) with one line naming the file.
"""

from __future__ import annotations

import contextlib
import os
import stat
import sys
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO, Any


class OutputError(ValueError):
    """An output that cannot be written safely; the message names the file."""


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


STDOUT = "-"


def is_stdout(path: Path | str | None) -> bool:
    """True for the output name `-`, the standard output."""
    return path is not None and str(path) == STDOUT


def check_output(path: Path | str, inputs: Iterable[Path | str] = ()) -> Path:
    """Refuse an output that is a folder or one of the inputs; return it as a Path."""
    path = Path(path)
    if str(path) == "":
        raise OutputError("output path is empty")
    if is_stdout(path):
        return path
    if path.is_dir():
        raise OutputError(f"{path}: is a folder, not a file")
    for src in inputs:
        if _same_file(path, Path(src)):
            raise OutputError(f"{path}: is also an input ({src}); choose another output")
    return path


def _in_place(path: Path) -> bool:
    """True for outputs that are written through, not replaced: fifos, devices, sockets."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return stat.S_ISFIFO(mode) or stat.S_ISCHR(mode) or stat.S_ISBLK(mode) or stat.S_ISSOCK(mode)


def _temp_beside(target: Path) -> tuple[int, Path]:
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    return fd, Path(tmp)


def _new_file_mode() -> int:
    """What open() would give a new file: 0666 less the umask (mkstemp's own is 0600). The umask
    is read from /proc where there is one: setting it to read it is not thread safe."""
    try:
        status = Path("/proc/self/status").read_text()
        mask = int(next(ln.split()[1] for ln in status.splitlines() if ln.startswith("Umask:")),
                   8)
    except (OSError, StopIteration, ValueError, IndexError):
        mask = os.umask(0)
        os.umask(mask)
    return 0o666 & ~mask


def _commit(tmp: Path, target: Path) -> None:
    try:  # keep the permissions of the file it replaces, or those of a new file
        mode = stat.S_IMODE(os.stat(target).st_mode)
    except OSError:
        mode = _new_file_mode()
    with contextlib.suppress(OSError):
        os.chmod(tmp, mode)
    os.replace(tmp, target)
    with contextlib.suppress(OSError):  # the rename itself reaches the disk
        dfd = os.open(target.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)


def temp_beside(path: Path | str, suffix: str = "") -> Path:
    """A new empty file beside ``path`` for a writer that is not a Python file object (a log
    writer), to be renamed over it with ``publish`` once complete; OutputError if impossible."""
    target = check_output(path).resolve()
    try:
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.",
                                   suffix=suffix or ".tmp")
    except OSError as exc:
        raise OutputError(f"{path}: cannot write there ({exc.strerror})") from None
    os.close(fd)
    return Path(tmp)


def publish(tmp: Path, path: Path | str) -> Path:
    """Rename a complete file written by temp_beside's caller over ``path`` (fsynced first;
    written through when ``path`` is a fifo or device); OutputError naming the file on failure,
    the temporary file removed and the old file untouched."""
    path = Path(path)
    try:
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        if _in_place(path):
            with open(tmp, "rb") as src, open(path, "wb") as dst:
                while chunk := src.read(1 << 20):
                    dst.write(chunk)
            tmp.unlink()
        else:
            _commit(tmp, path.resolve())
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"{path}: not written ({exc.strerror}); the old file is unchanged") \
            from None
    return path


@contextlib.contextmanager
def output_file(path: Path | str, mode: str = "w", inputs: Iterable[Path | str] = (),
                **open_kwargs: Any) -> Iterator[IO[Any]]:
    """Open an output for writing ("w" text or "wb" binary) with the rules of this module."""
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    path = check_output(path, inputs)
    if is_stdout(path):
        stream: IO[Any] = sys.stdout if mode == "w" else sys.stdout.buffer
        yield stream
        stream.flush()
        return
    if _in_place(path):
        with open(path, mode, **open_kwargs) as f:
            yield f
        return
    target = path.resolve()  # through symlinks: replace the file, keep the link
    try:
        fd, tmp = _temp_beside(target)
    except OSError as exc:  # a missing folder, no permission
        raise OutputError(f"{path}: cannot write there ({exc.strerror})") from None
    try:
        with os.fdopen(fd, mode, **open_kwargs) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        _commit(tmp, target)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"{path}: not written ({exc.strerror}); the old file is unchanged") \
            from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text(path: Path | str, text: str, inputs: Iterable[Path | str] = ()) -> Path:
    """A whole text file (UTF-8) through output_file."""
    with output_file(path, "w", inputs, encoding="utf-8", newline="") as f:
        f.write(text)
    return Path(path)


def output_set(files: dict[Path, bytes], inputs: Iterable[Path | str] = ()) -> list[Path]:
    """Write several files as one set: all complete on disk before any replaces its target."""
    paths = [check_output(p, inputs) for p in files]
    staged: list[tuple[Path, Path]] = []
    current = paths[0]
    try:
        for path, data in zip(paths, files.values(), strict=True):
            current = path
            target = path.resolve()
            fd, tmp = _temp_beside(target)
            staged.append((tmp, target))
            with os.fdopen(fd, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
    except OSError as exc:
        for tmp, _ in staged:
            tmp.unlink(missing_ok=True)
        raise OutputError(f"{current}: not written ({exc.strerror}); the old files are "
                          "unchanged") from None
    for tmp, target in staged:
        _commit(tmp, target)
    return paths
