"""The AprilTag layouts (``ftc_gym/apriltags.py``): poses as the FTC SDK gives them, and
each tag's facing derived from its quaternion against the wall it hangs on."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ftc_gym.apriltags import TAG_LIBRARIES, AprilTag, tag_library

#: (season, tag id) -> (facing yaw, tilt) in degrees, from the wall each tag is on.
EXPECTED = {
    ("decode", 20): (54.05, 0.0),  # blue goal, (-X, -Y) corner, face towards the field
    ("decode", 24): (-54.05, 0.0),
    ("into_the_deep", 11): (0.0, 0.0),  # audience wall (-X): faces +X
    ("into_the_deep", 16): (0.0, 0.0),
    ("into_the_deep", 12): (-90.0, 0.0),  # blue alliance wall (+Y): faces -Y
    ("into_the_deep", 13): (180.0, 0.0),  # rear wall (+X): faces -X
    ("into_the_deep", 14): (180.0, 0.0),
    ("into_the_deep", 15): (90.0, 0.0),  # red alliance wall (-Y): faces +Y
    **{("centerstage", i): (180.0, 30.0) for i in range(1, 7)},  # backdrops, tilted up
    **{("centerstage", i): (0.0, 0.0) for i in range(7, 11)},  # audience wall
}


def _tag(season: str, tag_id: int) -> AprilTag:
    return next(t for t in tag_library(season) if t.id == tag_id)


@pytest.mark.parametrize("season, tag_id", sorted(EXPECTED))
def test_facing_from_the_quaternion_is_the_walls(season: str, tag_id: int) -> None:
    yaw, tilt = EXPECTED[(season, tag_id)]
    t = _tag(season, tag_id)
    got = math.degrees(t.facing_yaw)
    assert abs(math.remainder(got - yaw, 360.0)) < 0.01, (season, tag_id, got)
    assert math.degrees(t.tilt) == pytest.approx(tilt, abs=0.01)


def test_every_tag_with_a_pose_faces_into_the_field_with_its_y_axis_down() -> None:
    for season, tags in TAG_LIBRARIES.items():
        for t in tags:
            if not t.localizes:
                continue
            n = t.normal
            assert np.dot(n[:2], -np.asarray(t.position[:2])) > 0.0, (season, t.id)
            r = t.rotation()
            np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-6)
            # +x right, +y down as one looks at the tag: y points down (tilted with the face)
            assert r[2, 1] < -0.8, (season, t.id)
            assert abs(r[2, 0]) < 1e-6, (season, t.id)  # x stays horizontal


def test_the_sdk_poses_and_sizes() -> None:
    ids = {s: [t.id for t in tags] for s, tags in TAG_LIBRARIES.items()}
    assert ids == {
        "decode": [20, 21, 22, 23, 24],
        "into_the_deep": [11, 12, 13, 14, 15, 16],
        "centerstage": list(range(1, 11)),
    }
    assert _tag("decode", 20).position == (-58.3727, -55.6425, 29.5)
    assert _tag("into_the_deep", 12).position == (0.0, 70.25, 5.75)
    assert _tag("centerstage", 7).size == 5.0 and _tag("centerstage", 8).size == 2.0
    assert all(t.size == 4.0 for t in tag_library("into_the_deep"))


def test_decode_localizes_on_its_two_goal_tags_only() -> None:
    assert [t.id for t in tag_library("decode") if t.localizes] == [20, 24]
    obelisk = _tag("decode", 22)
    assert obelisk.name == "Obelisk_PGP" and obelisk.size == 6.5
    with pytest.raises(ValueError, match="has no field pose"):
        obelisk.rotation()


@pytest.mark.parametrize(
    "kwargs, needle",
    [
        ({"id": -1}, r"id must be an int >= 0"),
        ({"id": True}, r"id must be an int >= 0"),
        ({"size": 0.0}, r"size must be in \(0, 100\] in"),
        ({"quaternion": None}, r"position and quaternion must be given together"),
        ({"quaternion": (1.0, 0.0, 0.0, 0.1)}, r"quaternion \(w, x, y, z\) must have norm 1"),
        ({"position": (0.0, math.nan, 1.0)}, r"position\[1\] must be finite"),
        ({"position": (0.0, 1e7, 1.0)}, r"position\[1\] must be in \[-1e\+06, 1e\+06\] in"),
        ({"position": (0.0, 1.0)}, r"position must be 3 numbers"),
        ({"position": "abc"}, r"position\[0\] must be a real number"),
        ({"quaternion": 5}, r"quaternion must be 4 numbers"),
    ],
)
def test_bad_tags_name_the_parameter(kwargs: dict, needle: str) -> None:
    base = {
        "id": 1,
        "name": "t",
        "size": 2.0,
        "position": (0.0, 0.0, 1.0),
        "quaternion": (1.0, 0.0, 0.0, 0.0),
    }
    with pytest.raises(ValueError, match=needle):
        AprilTag(**{**base, **kwargs})


def test_unknown_library_lists_the_seasons() -> None:
    with pytest.raises(ValueError, match=r"one of \['centerstage', 'decode', 'into_the_deep'\]"):
        tag_library("freight_frenzy")
