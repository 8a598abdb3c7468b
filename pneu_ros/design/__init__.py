"""The design stages (paper Sec. 4): from a rest surface and its targets to a design tet mesh.

- :mod:`.chambers`: target deformations, always-rigid regions, chambers (Sec. 4.1–4.2);
- :mod:`.frame`: the frame structure around the chambers (Sec. 4.3);
- :mod:`.design_mesh`: the design tet mesh with a label and a frame group per tet (Sec. 5.1);
- :mod:`.pipeline`: ``pneu design``: the stages, then the optimization, resumable;
- :mod:`.scenes`: the paper's test scenes, made by code.
"""

from .chambers import ChamberLayout, ChamberParams, build_chamber_layout
from .design_mesh import DesignMesh, build_design_mesh
from .frame import FrameParams, FrameStructure, build_frame_from_layout
from .pipeline import read_design_inputs, run_design_pipeline
from .scenes import SCENE_NAMES, Scene, make_scene, write_scene_surfaces

__all__ = [
    "SCENE_NAMES", "ChamberLayout", "ChamberParams", "DesignMesh", "FrameParams", "FrameStructure", "Scene",
    "build_chamber_layout", "build_design_mesh", "build_frame_from_layout", "make_scene", "read_design_inputs",
    "run_design_pipeline", "write_scene_surfaces",
]
