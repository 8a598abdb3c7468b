"""What the generators in scripts/ share: write generated files, or with ``--check`` only say
which are out of date (exit 1), so that a test can fail on a stale one."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path


def write_or_check(files: Mapping[Path, str], root: Path, argv: Sequence[str]) -> int:
    """Write every file of ``files`` whose text differs (``--check``: write nothing), print each
    one's path relative to ``root``, and return the exit code."""
    check = "--check" in argv
    stale = [path for path, text in files.items() if not path.is_file() or path.read_text() != text]
    for path in stale:
        if not check:
            path.write_text(files[path])
        print(f"{'out of date' if check else 'written'}: {path.relative_to(root)}")
    return 1 if stale and check else 0
