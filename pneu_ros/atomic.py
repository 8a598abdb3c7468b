"""Atomic file and directory output: a reader never sees a half-written result."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


# mkstemp/mkdtemp create private (0600/0700) entries; outputs get the modes a plain open() or
# mkdir() would have given them, so that other users can read a design or a print job.
_UMASK = _umask()
FILE_MODE = 0o666 & ~_UMASK
DIRECTORY_MODE = 0o777 & ~_UMASK


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only on success.

    The temporary name keeps the suffix, so writers that pick a format by extension work.
    """
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{final.stem}.", suffix=final.suffix, dir=final.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, final)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


def _staging_prefix(final: Path) -> str:
    return f".{final.name}.atom-"


def recover_directory(path: str | os.PathLike[str]) -> None:
    """Repair what a killed :func:`atomic_directory` left beside ``path``.

    - ``.NAME.old`` without ``NAME``: the kill came between the two renames; the old result is
      moved back.
    - ``.NAME.old`` beside ``NAME``: the kill came after them; the old copy is removed.
    - staging directories ``.NAME.atom-<pid>-*`` whose process is gone are removed.
    """
    final = Path(path)
    old = final.with_name(f".{final.name}.old")
    if old.is_dir():
        if final.exists():
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(old, final)
    if not final.parent.is_dir():
        return
    prefix = _staging_prefix(final)
    for entry in final.parent.iterdir():
        if entry.name.startswith(prefix) and entry.is_dir():
            pid_text = entry.name[len(prefix):].split("-", 1)[0]
            if pid_text.isdigit() and not _process_alive(int(pid_text)):
                shutil.rmtree(entry, ignore_errors=True)


def recover_before_reading(path: str | os.PathLike[str]) -> None:
    """:func:`recover_directory` for a reader: a result left in ``.NAME.old`` by a writer killed
    between its renames is moved back, so that it can be read. Where the parent cannot be
    written (a read-only copy) nothing is repaired and the reader sees what is there."""
    try:
        recover_directory(path)
    except OSError:
        pass


def check_creatable(path: str | os.PathLike[str], option: str = "-o") -> None:
    """Refuse, before any work, an output ``path`` that cannot be created or replaced: its nearest
    existing ancestor must be a writable directory. InputError names ``option`` and the path."""
    from .errors import InputError

    final = Path(path).absolute()
    ancestor = final.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise InputError(f"{option} {path}: cannot be created ({ancestor} is not a directory)")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise InputError(f"{option} {path}: cannot be created ({ancestor} is not writable)")
    # The staging copy beside it is named .NAME.atom-<pid>-<random>: that must fit too.
    longest = os.pathconf(ancestor, "PC_NAME_MAX") - len(".atom-4194304-xxxxxxxx.")
    for part in final.relative_to(ancestor).parts:
        if len(os.fsencode(part)) > longest:
            raise InputError(f"{option} {path}: cannot be created (name too long: {len(os.fsencode(part))} "
                             f"bytes, at most {longest} here)")


@contextlib.contextmanager
def atomic_directory(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a fresh staging directory; on success it replaces ``path`` as a whole.

    Files already in ``path`` are copied into the staging directory first, so that a stage
    can add to an existing bundle (resume) without ever leaving it half-updated. What an
    earlier, killed call left behind is repaired first (:func:`recover_directory`).
    """
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    recover_directory(final)
    staging = Path(tempfile.mkdtemp(prefix=f"{_staging_prefix(final)}{os.getpid()}-", dir=final.parent))
    try:
        if final.is_dir():
            shutil.copytree(final, staging, dirs_exist_ok=True)
        yield staging
        os.chmod(staging, DIRECTORY_MODE)
        if final.exists():
            old = final.with_name(f".{final.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(final, old)
            os.replace(staging, final)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(staging, final)
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
