"""Fabrication outputs (paper Sec. 6): palette quantization, air channels, print surfaces, split plan, report.

Entry points: :func:`fabricate` on explicit arrays (:class:`FabricationInput`),
:func:`write_fabrication` to write the result, :func:`fabricate_bundle` for a design bundle.
"""

from .bundle import fabricate_bundle, load_fabrication_input
from .channels import Channel, ChannelParams, channel_connects, channel_is_open, route_channels
from .output import write_fabrication
from ..optimize.palette import Material, Palette, Quantization, load_palette, quantize_design
from .parts import PartSurface, make_parts_manifold
from .pipeline import FabricateParams, FabricationInput, FabricationResult, fabricate, fem_shape_solver
from .split import CutPlane, split_surface, suggest_cut_planes

__all__ = [
    "Channel", "ChannelParams", "CutPlane", "FabricateParams", "FabricationInput", "FabricationResult", "Material",
    "Palette", "PartSurface", "Quantization", "channel_connects", "channel_is_open", "fabricate", "fabricate_bundle",
    "fem_shape_solver", "load_fabrication_input", "load_palette",
    "make_parts_manifold", "quantize_design", "route_channels", "split_surface", "suggest_cut_planes",
    "write_fabrication",
]
