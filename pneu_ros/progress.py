"""Progress lines of long work: to the standard ``logging`` tree and to an optional callback.

The core library never prints. Each stage reports through :func:`reporter`: every line goes to
``logging.getLogger(<stage module>)`` at INFO (silent unless the application configures
logging), and to the caller's callback if it gave one (the ``pneu`` tool prints it, a node
forwards it to its ROS logger).
"""

from __future__ import annotations

import logging
from collections.abc import Callable


def reporter(name: str, callback: Callable[[str], object] | None = None) -> Callable[[str], None]:
    """A ``say(line)`` for the module ``name`` (pass ``__name__``).

    >>> lines = []
    >>> say = reporter("pneu_ros.design.pipeline", lines.append)
    >>> say("chambers: 1 chamber(s) in 3.1 s")
    >>> lines
    ['chambers: 1 chamber(s) in 3.1 s']
    """
    logger = logging.getLogger(name)

    def say(line: str) -> None:
        logger.info(line)
        if callback is not None:
            callback(line)

    return say
