"""The frame structure around the chambers (paper Sec. 4.3): principal-direction field, quad
layout, struts and their union.

Main entry: :func:`build_frame_from_layout` (a :class:`~pneu_ros.design.chambers.ChamberLayout`
in, a :class:`FrameStructure` out). Modules:

- :mod:`.structure`: the stage, its parameters (:class:`FrameParams`) and its result;
- :mod:`.field`: the smoothed principal-direction cross field on a chamber surface;
- :mod:`.quads`: the field-aligned quad layout;
- :mod:`.geometry`: point location, offsets, remeshing and the frame layer surfaces;
- :mod:`.plot`: the stage's picture.
"""

from .field import SurfaceField, smooth_principal_field
from .geometry import frame_layer, inside_surface, locate_points, remesh_uniform, surface_distance
from .quads import QuadLayout, extract_quad_layout, split_long_edges
from .structure import FrameParams, FrameStructure, build_frame, build_frame_from_layout, frame_summary

__all__ = [
    "FrameParams", "FrameStructure", "QuadLayout", "SurfaceField", "build_frame", "build_frame_from_layout",
    "extract_quad_layout", "frame_layer", "frame_summary", "inside_surface", "locate_points", "remesh_uniform",
    "smooth_principal_field", "split_long_edges", "surface_distance",
]
