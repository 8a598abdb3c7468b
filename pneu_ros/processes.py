"""Child processes that do not outlive their parent."""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Callable


def die_with_parent(signal_number: int = signal.SIGINT) -> Callable[[], None] | None:
    """A ``preexec_fn`` making the child get ``signal_number`` when this process dies (Linux).

    A ``pneu graph`` killed with SIGKILL cannot stop its nodes; the kernel then sends each one
    this signal instead (SIGINT: the valve driver vents on the way out, as on Ctrl-C). None on
    other systems.
    """
    if not sys.platform.startswith("linux"):
        return None
    import ctypes

    # Looked up here, in the parent: the child of a threaded parent must not import anything
    # between fork and exec (the import lock may be held by a thread that no longer exists).
    prctl = ctypes.CDLL(None, use_errno=True).prctl
    pr_set_pdeathsig = 1
    parent = os.getpid()

    def arrange() -> None:
        prctl(pr_set_pdeathsig, signal_number)
        if os.getppid() != parent:  # the parent died before the request took effect
            os.kill(os.getpid(), signal_number)
    return arrange
