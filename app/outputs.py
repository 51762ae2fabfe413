"""Output files of the command line: checked before any work starts, written atomically (a temp file
in the same folder, then a rename), and never replacing an existing file unless the user says --force."""
from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from pathlib import Path
from typing import Iterable, Iterator


class OutputError(Exception):
    """An output path cannot be written; the message is one line naming the flag and the path."""


def _show(path) -> str:
    s = str(path)
    return s if s.isprintable() and len(s) <= 300 else repr(s)[:300]


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_output(flag: str, path: str | os.PathLike, *, force: bool = False,
                 protect: Iterable[str | os.PathLike] = (), replace_ok: bool = False) -> Path:
    """`path` as a Path if `flag`'s file can be written there, else OutputError saying why.

    Refused: an empty name, a folder, a device or pipe (writing /dev/full through a rename would replace
    the device), a missing or unwritable folder, an existing file without `force` (or `replace_ok`,
    for files a resume continues), and any file in `protect` (the input) without `force`."""
    text = os.fspath(path)
    if not text or "\x00" in text:
        raise OutputError(f"{flag} {_show(text)}: not a file name")
    p = Path(text)
    try:
        st = p.stat()
    except FileNotFoundError:
        st = None
    except OSError as e:
        raise OutputError(f"{flag} {_show(p)}: cannot use this path: {e.strerror}") from None
    if st is not None:
        if stat.S_ISDIR(st.st_mode):
            raise OutputError(f"{flag} {_show(p)}: is a folder; give a file name inside it")
        if not stat.S_ISREG(st.st_mode):
            raise OutputError(f"{flag} {_show(p)}: is not a regular file (a device, pipe or socket); "
                              f"give an ordinary file name")
        if not force:
            if any(_same_file(p, Path(q)) for q in protect):
                raise OutputError(f"{flag} {_show(p)}: is the input preset; add --force to replace it")
            if not replace_ok:
                raise OutputError(f"{flag} {_show(p)}: exists; add --force to replace it")
    folder = p.parent
    if not folder.is_dir():
        raise OutputError(f"{flag} {_show(p)}: folder {_show(folder)} does not exist")
    try:  # the real test of writability (permissions, read-only mounts, ACLs)
        fd, probe = tempfile.mkstemp(prefix=f".{p.name[:100]}.", suffix=".tmp", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise OutputError(f"{flag} {_show(p)}: cannot write in folder {_show(folder)}: {e.strerror}") from None
    return p


@contextlib.contextmanager
def atomic_output(flag: str, path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temp path beside `path` for a writer; on success fsync it and rename it onto `path`.

    If the writer or the rename fails (a full disk, say), the temp file is removed, the old `path`
    is left as it was, and OutputError says why in one line."""
    p = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name[:100]}.", suffix=".tmp", dir=p.parent)
        os.close(fd)
    except OSError as e:
        raise OutputError(f"cannot write {flag} {_show(p)}: {e.strerror}") from None
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, p)
    except OSError as e:
        _unlink(tmp)
        raise OutputError(f"cannot write {flag} {_show(p)}: {e.strerror or e}; "
                          f"{'the old file is unchanged' if p.exists() else 'nothing was written'}") from None
    except BaseException:
        _unlink(tmp)
        raise


def write_text(flag: str, path: str | os.PathLike, text: str) -> Path:
    """Write `text` to `path` atomically (atomic_output)."""
    with atomic_output(flag, path) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
    return Path(path)


def _unlink(path) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass
