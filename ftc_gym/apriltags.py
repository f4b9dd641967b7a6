"""AprilTag layouts of the FTC fields of recent seasons, with each tag's facing.

Source: the FTC SDK's ``AprilTagGameDatabase`` (``org.firstinspires.ftc.vision.apriltag``,
SDK 10/11; the copy read is deltacv/EOCV-Sim's
``Vision/src/main/java/org/firstinspires/ftc/vision/apriltag/AprilTagGameDatabase.java``):
``addTag(id, name, size, VectorF(x, y, z), DistanceUnit.INCH, Quaternion(w, x, y, z))``.
Sizes are the tag's black square in inches.

Frames. The FTC field frame has its origin at the field's centre on the mat, +Z up, and
counter-clockwise rotations positive. Its +X/+Y depend on the season: seen from the
centre of the red alliance wall, +X points right and +Y away from that wall. On the
INTO THE DEEP and CENTERSTAGE fields +X points away from the audience; on the DECODE
field, whose alliances are swapped, +X points towards the audience and both goals lie
at -X. Each quaternion rotates the SDK's *tag frame* into the field frame: +x right and
+y down as one looks at the tag, +z into the tag. So a tag's face points along -z of
its frame (:attr:`AprilTag.normal`), derived here from the quaternion, never typed in.

DECODE's obelisk tags (21-23) have no field pose: they say which motif is in play and
give no position fix, so the DECODE field localizes on its two goal tags (20, 24) only.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ftc_gym._validate import check_coord, check_range, check_real

__all__ = ["AprilTag", "TAG_LIBRARIES", "tag_library"]

#: How far a quaternion's norm may be from 1 (the SDK's values have 7 digits).
QUATERNION_TOLERANCE = 1e-5


@dataclass(frozen=True)
class AprilTag:
    """One tag: its ``id``, ``name``, ``size`` (the black square's side, in), and, when it
    has a field pose, ``position`` (its centre ``(x, y, z)``, in, field frame) and
    ``quaternion`` (``(w, x, y, z)``, the tag frame rotated into the field frame)."""

    id: int
    name: str
    size: float
    position: tuple[float, float, float] | None = None
    quaternion: tuple[float, float, float, float] | None = None

    def __post_init__(self) -> None:
        where = f"AprilTag {self.name!r}"
        if isinstance(self.id, bool) or not isinstance(self.id, int) or self.id < 0:
            raise ValueError(f"{where}: id must be an int >= 0, got {self.id!r}")
        check_range(f"{where}: size", self.size, 0.0, 100.0, low_open=True, unit="in")
        if (self.position is None) != (self.quaternion is None):
            raise ValueError(f"{where}: position and quaternion must be given together")
        if self.position is None:
            return
        _numbers(f"{where}: position", self.position, 3, check_coord)
        q = _numbers(f"{where}: quaternion", self.quaternion, 4, check_real)
        norm = math.sqrt(sum(v * v for v in q))
        if abs(norm - 1.0) > QUATERNION_TOLERANCE:
            raise ValueError(
                f"{where}: quaternion (w, x, y, z) must have norm 1 (within "
                f"{QUATERNION_TOLERANCE}), got norm {norm!r}"
            )

    @property
    def localizes(self) -> bool:
        """True when the tag has a field pose (a detection of it gives a position fix)."""
        return self.position is not None

    def rotation(self) -> np.ndarray:
        """The ``(3, 3)`` rotation of the tag frame into the field frame (columns: the tag's
        x, y, z axes in field coordinates), from the normalised quaternion."""
        if self.quaternion is None:
            raise ValueError(f"AprilTag {self.name!r} has no field pose")
        w, x, y, z = np.asarray(self.quaternion, dtype=np.float64) / np.linalg.norm(self.quaternion)
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )

    @property
    def normal(self) -> np.ndarray:
        """The unit vector the tag's face points along (out of the tag, towards a camera
        that sees it), in the field frame: -z of the tag frame."""
        return -self.rotation()[:, 2]

    @property
    def facing_yaw(self) -> float:
        """The heading the face points along, in the field's XY plane (rad, (-pi, pi])."""
        n = self.normal
        return math.atan2(n[1], n[0])

    @property
    def tilt(self) -> float:
        """The face's elevation (rad): 0 for a tag on a vertical wall, > 0 tilted upward."""
        return math.asin(max(-1.0, min(1.0, float(self.normal[2]))))


def _numbers(
    name: str, value: object, n: int, check: Callable[[str, object], float]
) -> tuple[float, ...]:
    """``value`` as ``n`` numbers, each passed by ``check`` (named ``name[i]``)."""
    try:
        vals = tuple(value)  # type: ignore[arg-type]
    except TypeError:
        vals = ()
    if len(vals) != n:
        raise ValueError(f"{name} must be {n} numbers, got {value!r}")
    return tuple(check(f"{name}[{i}]", v) for i, v in enumerate(vals))


_FACES_PLUS_X = (0.5, -0.5, -0.5, 0.5)  # a tag on the -X wall (the audience wall)
_FACES_MINUS_X = (0.5, -0.5, 0.5, -0.5)  # a tag on the +X wall
_BACKDROP = (0.3535534, -0.6123724, 0.6123724, -0.3535534)  # on the backdrops near +X


def _decode() -> tuple[AprilTag, ...]:
    return (
        AprilTag(
            20,
            "BlueTarget",
            6.5,
            (-58.3727, -55.6425, 29.5),
            (0.2182149, -0.2182149, -0.6725937, 0.6725937),
        ),
        AprilTag(21, "Obelisk_GPP", 6.5),
        AprilTag(22, "Obelisk_PGP", 6.5),
        AprilTag(23, "Obelisk_PPG", 6.5),
        AprilTag(
            24,
            "RedTarget",
            6.5,
            (-58.3727, 55.6425, 29.5),
            (0.6725937, -0.6725937, -0.2182149, 0.2182149),
        ),
    )


def _into_the_deep() -> tuple[AprilTag, ...]:
    z = 5.75
    return (
        AprilTag(11, "BlueAudienceWall", 4.0, (-70.25, 46.83, z), _FACES_PLUS_X),
        AprilTag(12, "BlueAllianceWall", 4.0, (0.0, 70.25, z), (0.7071067, -0.7071067, 0.0, 0.0)),
        AprilTag(13, "BlueRearWall", 4.0, (70.25, 46.83, z), _FACES_MINUS_X),
        AprilTag(14, "RedRearWall", 4.0, (70.25, -46.83, z), _FACES_MINUS_X),
        AprilTag(15, "RedAllianceWall", 4.0, (0.0, -70.25, z), (0.0, 0.0, 0.7071067, -0.7071067)),
        AprilTag(16, "RedAudienceWall", 4.0, (-70.25, -46.83, z), _FACES_PLUS_X),
    )


def _centerstage() -> tuple[AprilTag, ...]:
    backdrop = [
        (1, "BlueAllianceLeft", 41.41),
        (2, "BlueAllianceCenter", 35.41),
        (3, "BlueAllianceRight", 29.41),
        (4, "RedAllianceLeft", -29.41),
        (5, "RedAllianceCenter", -35.41),
        (6, "RedAllianceRight", -41.41),
    ]
    audience = [
        (7, "RedAudienceWallLarge", 5.0, -40.625, 5.5),
        (8, "RedAudienceWallSmall", 2.0, -35.125, 4.0),
        (9, "BlueAudienceWallSmall", 2.0, 35.125, 4.0),
        (10, "BlueAudienceWallLarge", 5.0, 40.625, 5.5),
    ]
    return tuple(AprilTag(i, n, 2.0, (60.25, y, 4.0), _BACKDROP) for i, n, y in backdrop) + tuple(
        AprilTag(i, n, s, (-70.25, y, z), _FACES_PLUS_X) for i, n, s, y, z in audience
    )


#: The tag layouts by season: ``"decode"`` (2025-26), ``"into_the_deep"`` (2024-25),
#: ``"centerstage"`` (2023-24).
TAG_LIBRARIES: dict[str, tuple[AprilTag, ...]] = {
    "decode": _decode(),
    "into_the_deep": _into_the_deep(),
    "centerstage": _centerstage(),
}


def tag_library(name: str) -> tuple[AprilTag, ...]:
    """The tags of season ``name`` (a key of :data:`TAG_LIBRARIES`)."""
    try:
        return TAG_LIBRARIES[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"tag library must be one of {sorted(TAG_LIBRARIES)}, got {name!r}"
        ) from None
