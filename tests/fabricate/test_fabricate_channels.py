"""Channel routing: connectivity, cost preferences, ports, and the flood-fill check itself."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from fabricate_synthetic import synthetic_design

from pneu_ros.errors import InputError
from pneu_ros.fabricate import ChannelParams, channel_connects, route_channels
from pneu_ros.fabricate.channels import point_segment_distances, tets_on_faces
from pneu_ros.mesh import winding_number


@pytest.fixture(scope="module")
def design():
    return synthetic_design(with_targets=False)


def test_channel_opens_the_chamber_and_avoids_the_frame(design):
    (channel,) = route_channels(design.mesh, design.youngs_modulus, design.tet_kind, design.chamber_faces,
                                design.outer_faces)
    assert channel_connects(design.mesh, channel.tets, design.chamber_faces[0], design.outer_faces)
    assert np.isin(channel.path_tets[0], tets_on_faces(design.mesh, design.chamber_faces[0]))
    assert np.isin(channel.path_tets[-1], tets_on_faces(design.mesh, design.outer_faces))
    # The synthetic frame has soft windows between its struts: the path goes through one.
    assert not np.any(np.asarray(design.tet_kind)[channel.path_tets] == 2)
    centroids = design.mesh.vertices[design.mesh.tets[channel.tets]].mean(axis=1)
    assert np.all(point_segment_distances(centroids, channel.centerline) <= 2e-3 + 3e-3)
    assert channel.length > 0 and channel.radius == 2e-3
    # The centre line starts inside the chamber (winding number of its wall: +-1) and ends
    # outside the object, so the 2 mm solid around it opens the wall and the skin.
    v = design.mesh.vertices
    assert abs(winding_number(channel.centerline[:1], v, design.chamber_faces[0])[0]) > 0.99
    assert abs(winding_number(channel.centerline[-1:], v, design.outer_faces)[0]) < 0.01


def test_frame_cost_decides_whether_struts_are_crossed(design):
    cheap = ChannelParams(frame_cost=1.0, soft_cost=40.0)
    (channel,) = route_channels(design.mesh, design.youngs_modulus, design.tet_kind, design.chamber_faces,
                                design.outer_faces, cheap)
    # With the frame cheap and soft material dear, the path runs through struts.
    assert np.any(np.asarray(design.tet_kind)[channel.path_tets] == 2)


def test_given_port_is_used(design):
    port = np.array([0.0, 0.0, -0.018])  # the middle of the bottom cap
    (channel,) = route_channels(design.mesh, design.youngs_modulus, design.tet_kind, design.chamber_faces,
                                design.outer_faces, ports={0: port})
    assert np.linalg.norm(channel.port - port) <= ChannelParams().port_radius
    assert channel_connects(design.mesh, channel.tets, design.chamber_faces[0], design.outer_faces)
    with pytest.raises(InputError, match="no outer-surface triangle within 3 mm"):
        route_channels(design.mesh, design.youngs_modulus, design.tet_kind, design.chamber_faces,
                       design.outer_faces, ports={0: np.array([0.0, 0.0, 0.5])})
    with pytest.raises(InputError, match="chamber 3 does not exist"):
        route_channels(design.mesh, design.youngs_modulus, design.tet_kind, design.chamber_faces,
                       design.outer_faces, ports={3: port})


def test_channel_is_open_only_once_the_channel_is_cut_from_the_parts(design):
    from pneu_ros.fabricate import FabricateParams, channel_is_open, fabricate, make_parts_manifold
    result = fabricate(design, FabricateParams(simulate=False))
    (channel,) = result.channels
    cut = [(s.vertices, s.faces) for s in result.parts.values()]
    opened = channel_is_open(channel, cut, design.mesh.vertices, design.chamber_faces, design.outer_faces)
    assert opened["open"] and opened["samples_in_material"] == 0 and opened["samples"] > 10
    # The same parts before the cut block the centre line: the check looks at the surfaces.
    uncut, _, _ = make_parts_manifold(design.mesh.vertices, design.mesh.tets, result.label)
    blocked = channel_is_open(channel, [(s.vertices, s.faces) for s in uncut.values()], design.mesh.vertices,
                              design.chamber_faces, design.outer_faces)
    assert not blocked["open"] and blocked["samples_in_material"] > 0
    # A centre line that stops inside the object does not reach the outside.
    short = dataclasses.replace(channel, centerline=channel.centerline[: len(channel.centerline) // 2])
    openness = channel_is_open(short, cut, design.mesh.vertices, design.chamber_faces, design.outer_faces)
    assert not openness["ends_outside"]


def test_flood_fill_check_detects_sealed_and_leaking_channels(design):
    (channel,) = route_channels(design.mesh, design.youngs_modulus, design.tet_kind, design.chamber_faces,
                                design.outer_faces)
    # The path tets without the one on the outer surface do not reach the outside.
    assert not channel_connects(design.mesh, channel.path_tets[:-1], design.chamber_faces[0],
                                design.outer_faces)
    # A channel that touches another chamber is refused.
    assert not channel_connects(design.mesh, channel.tets, design.chamber_faces[0], design.outer_faces,
                                other_chamber_faces=[design.chamber_faces[0]])
    assert not channel_connects(design.mesh, [], design.chamber_faces[0], design.outer_faces)


def test_two_chambers_channels_avoid_the_other_chamber_and_prefer_stiff_material():
    from fabricate_synthetic import two_chamber_design

    from pneu_ros.fabricate import FabricateParams, fabricate

    two = two_chamber_design()
    kind = np.asarray(two.tet_kind)
    stiff_first = route_channels(two.mesh, two.youngs_modulus, two.tet_kind, two.chamber_faces, two.outer_faces)
    uniform = route_channels(two.mesh, two.youngs_modulus, two.tet_kind, two.chamber_faces, two.outer_faces,
                             ChannelParams(soft_cost=1.0))
    for channel, plain in zip(stiff_first, uniform, strict=True):
        other = [two.chamber_faces[1 - channel.chamber]]
        assert channel_connects(two.mesh, channel.tets, two.chamber_faces[channel.chamber], two.outer_faces, other)
        # The rigid band between the chambers is cheap: the weighted path runs through it,
        # the unweighted (shortest) one mostly does not.
        assert np.mean(kind[channel.path_tets] == 1) > 0.5 > np.mean(kind[plain.path_tets] == 1)
    for wall in (1.0e-3, 2.5e-3):
        result = fabricate(two, FabricateParams(simulate=False, min_wall_thickness=wall))
        walls = result.checks["min_wall_thickness"]["walls_m"]
        assert walls["channel of bottom to top"] >= wall and walls["channel of top to bottom"] >= wall
        assert walls["channel of bottom to channel of top"] >= wall
        assert result.all_checks_pass, result.failed_checks
        assert {c for plane in result.planes for c in plane.opens_chambers} == {0, 1}
