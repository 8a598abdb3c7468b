"""Every built-in scene through every stage at --coarse: the four-way bending cylinder, the
gripper and the frog (every_scene.py)."""

import pytest
from every_scene import OBJECTS, design_scene_coarse


@pytest.mark.parametrize("name", OBJECTS)
def test_the_scene_gets_through_every_stage(name, tmp_path) -> None:  # type: ignore[no-untyped-def]
    design_scene_coarse(name, tmp_path / "design")
