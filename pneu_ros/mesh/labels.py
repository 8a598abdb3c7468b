"""The two per-tet labellings of a design, each with one home.

:class:`ChamberLabel` is the chamber stage's label of the chamber tet mesh (paper Sec. 4.2):
always rigid, soft, or the index (>= 0) of the chamber the tet belongs to. :class:`TetKind` is
the design mesh's kind of every tet (Sec. 4.3 onwards): soft base material, always rigid, or a
frame tet whose material the optimizer chooses. Both are IntEnums, so numpy arrays of plain
integers compare against them directly (``labels == ChamberLabel.ALWAYS_RIGID``) and files keep
storing integers.
"""

from __future__ import annotations

from enum import IntEnum


class ChamberLabel(IntEnum):
    """Chamber-stage tet labels; a label >= 0 is a chamber index."""

    ALWAYS_RIGID = -2
    SOFT = -1


class TetKind(IntEnum):
    """Design-mesh tet kinds (``tet_kind`` in bundles and fabrication inputs)."""

    SOFT = 0
    RIGID = 1
    FRAME = 2
