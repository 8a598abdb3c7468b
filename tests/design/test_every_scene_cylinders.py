"""Every built-in scene through every stage at --coarse: the cylinders, the cubes and the heart
(every_scene.py)."""

import pytest
from every_scene import CYLINDERS_AND_CUBES, OBJECTS, design_scene_coarse

from pneu_ros.design.scenes import SCENE_NAMES


def test_the_two_files_cover_every_scene() -> None:
    assert sorted(CYLINDERS_AND_CUBES + OBJECTS) == sorted(SCENE_NAMES)


@pytest.mark.parametrize("name", CYLINDERS_AND_CUBES)
def test_the_scene_gets_through_every_stage(name, tmp_path) -> None:  # type: ignore[no-untyped-def]
    design_scene_coarse(name, tmp_path / "design")
