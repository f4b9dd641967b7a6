"""Fields: walls, wall images (camera landmarks) and obstacles, with the paper's presets.

Units: inches. Field frame: x right, y up (paper Figure 5 and 7).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ftc_gym._validate import check_coord, check_point, check_range, from_dict
from ftc_gym.apriltags import AprilTag, tag_library

__all__ = [
    "Image",
    "CircleObstacle",
    "RectObstacle",
    "Field",
    "accuracy_field",
    "freight_frenzy_field",
    "FIELD_PRESETS",
    "get_field",
]


@dataclass(frozen=True)
class Image:
    """A navigation image taped to a wall: a segment from ``p1`` to ``p2`` (inches)."""

    p1: tuple[float, float]
    p2: tuple[float, float]
    name: str = ""

    def __post_init__(self) -> None:
        p1 = check_point("Image.p1", self.p1)
        p2 = check_point("Image.p2", self.p2)
        if math.dist(p1, p2) <= 1e-9:
            raise ValueError(f"Image {self.name!r} needs two distinct end points, got {p1} twice")
        object.__setattr__(self, "p1", p1)
        object.__setattr__(self, "p2", p2)

    @property
    def centre(self) -> tuple[float, float]:
        """Centre of the image (inches); the camera's distance is measured to it."""
        return ((self.p1[0] + self.p2[0]) / 2.0, (self.p1[1] + self.p2[1]) / 2.0)


@dataclass(frozen=True)
class CircleObstacle:
    """A round obstacle (e.g. the shipping hub): centre and radius in inches."""

    centre: tuple[float, float]
    radius: float
    name: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre", check_point("CircleObstacle.centre", self.centre))
        r = check_range("CircleObstacle.radius", self.radius, 0.0, low_open=True, unit="in")
        object.__setattr__(self, "radius", r)

    def distance(self, x: float, y: float) -> float:
        """Signed distance (inches) from the point to the obstacle's edge (< 0 inside)."""
        return math.hypot(x - self.centre[0], y - self.centre[1]) - self.radius


@dataclass(frozen=True)
class RectObstacle:
    """An axis-aligned rectangular obstacle (e.g. a barrier), bounds in inches."""

    xmin: float
    xmax: float
    ymin: float
    ymax: float
    name: str = ""

    def __post_init__(self) -> None:
        for k in ("xmin", "xmax", "ymin", "ymax"):
            object.__setattr__(self, k, check_coord(f"RectObstacle.{k}", getattr(self, k)))
        if not (self.xmax > self.xmin and self.ymax > self.ymin):
            raise ValueError(
                f"RectObstacle {self.name!r} needs xmax > xmin and ymax > ymin, got "
                f"x in [{self.xmin}, {self.xmax}], y in [{self.ymin}, {self.ymax}]"
            )

    def distance(self, x: float, y: float) -> float:
        """Signed distance (inches) from the point to the rectangle (< 0 inside)."""
        dx = max(self.xmin - x, 0.0, x - self.xmax)
        dy = max(self.ymin - y, 0.0, y - self.ymax)
        if dx == 0.0 and dy == 0.0:
            return -min(x - self.xmin, self.xmax - x, y - self.ymin, self.ymax - y)
        return math.hypot(dx, dy)


Obstacle = CircleObstacle | RectObstacle


def _obstacle(value: Any, name: str) -> Any:
    """An obstacle, or one from a dict (``centre``/``radius``: circle; ``xmin``..: rect)."""
    if isinstance(value, dict):
        cls = CircleObstacle if "centre" in value or "radius" in value else RectObstacle
        return from_dict(cls, value, name)
    return value


def _as_tuple(name: str, value: object, what: str) -> tuple:
    """``value`` as a tuple, or ``ValueError`` naming ``name`` (e.g. for None)."""
    try:
        return tuple(value)  # type: ignore[arg-type]
    except TypeError:
        raise ValueError(
            f"{name} must be a sequence of {what} (may be empty), got {value!r}"
        ) from None


def _items(name: str, value: object, cls: type) -> tuple:
    """``value`` as a tuple of ``cls`` (each a ``cls`` or a dict of its fields, as JSON
    gives them); ``ValueError`` names the entry that is neither."""
    items = tuple(
        from_dict(cls, v, f"{name}[{i}]") if isinstance(v, dict) else v
        for i, v in enumerate(_as_tuple(name, value, cls.__name__))
    )
    for i, v in enumerate(items):
        if not isinstance(v, cls):
            a = "an" if cls.__name__[0] in "AEIOU" else "a"
            raise ValueError(f"{name}[{i}] must be {a} {cls.__name__}, got {type(v).__name__}")
    return items


@dataclass(frozen=True)
class Field:
    """A rectangular walled field with wall images, AprilTags and obstacles (inches).

    Obstacles are drawn and can be queried (:meth:`clearance`); the reference
    simulation has no collisions, so they do not stop the robot. ``tags``
    (:class:`~ftc_gym.apriltags.AprilTag`, in the FTC field frame): when any has a field
    pose the camera localizes on the tags (``Camera``'s tag model) and ignores the images.
    """

    xmin: float
    xmax: float
    ymin: float
    ymax: float
    images: tuple[Image, ...] = ()
    obstacles: tuple[Obstacle, ...] = ()
    name: str = "custom"
    tags: tuple[AprilTag, ...] = ()

    def __post_init__(self) -> None:
        for k in ("xmin", "xmax", "ymin", "ymax"):
            object.__setattr__(self, k, check_coord(f"Field.{k}", getattr(self, k)))
        if not (self.xmax > self.xmin and self.ymax > self.ymin):
            raise ValueError(
                "Field walls need xmax > xmin and ymax > ymin, got "
                f"x in [{self.xmin}, {self.xmax}], y in [{self.ymin}, {self.ymax}]"
            )
        images = _items("Field.images", self.images, Image)
        obstacles = tuple(
            _obstacle(ob, f"Field.obstacles[{i}]")
            for i, ob in enumerate(
                _as_tuple("Field.obstacles", self.obstacles, "CircleObstacle / RectObstacle")
            )
        )
        for i, ob in enumerate(obstacles):
            if not isinstance(ob, (CircleObstacle, RectObstacle)):
                raise ValueError(
                    f"Field.obstacles[{i}] must be a CircleObstacle or RectObstacle, "
                    f"got {type(ob).__name__}"
                )
        tags = _items("Field.tags", self.tags, AprilTag)
        object.__setattr__(self, "images", images)
        object.__setattr__(self, "obstacles", obstacles)
        object.__setattr__(self, "tags", tags)
        arr = np.array([[*im.p1, *im.p2] for im in images], dtype=np.float64).reshape(-1, 4)
        arr.setflags(write=False)
        # a plain attribute, not a dataclass field: asdict() (and so a gymnasium spec's
        # JSON) holds the field's settings only
        object.__setattr__(self, "_images_array", arr)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)`` of the walls (inches)."""
        return (self.xmin, self.xmax, self.ymin, self.ymax)

    @property
    def landmark_tags(self) -> tuple[AprilTag, ...]:
        """The tags the camera localizes on (those with a field pose), in the camera's
        order; when there are any, the camera sees them instead of the wall images."""
        return tuple(t for t in self.tags if t.localizes)

    @property
    def images_array(self) -> np.ndarray:
        """Images as a read-only ``(K, 4)`` float64 array of ``[x1, y1, x2, y2]`` (inches)."""
        return self._images_array

    def contains(self, x: float, y: float) -> bool:
        """True when the point (inches) is inside the walls (boundary included)."""
        return self.xmin <= x <= self.xmax and self.ymin <= y <= self.ymax

    def clearance(self, x: float, y: float) -> float:
        """Distance (inches) from the point to the nearest obstacle or wall (< 0: inside one)."""
        d = min(x - self.xmin, self.xmax - x, y - self.ymin, self.ymax - y)
        for ob in self.obstacles:
            d = min(d, ob.distance(x, y))
        return d

    def first_blocked(self, xy: np.ndarray) -> int:
        """Index of the first point of ``xy`` ``(n, 2)`` (inches) outside the walls or
        inside an obstacle, or -1 if every point is clear."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        x, y = xy[:, 0], xy[:, 1]
        bad = (x < self.xmin) | (x > self.xmax) | (y < self.ymin) | (y > self.ymax)
        for ob in self.obstacles:
            if isinstance(ob, CircleObstacle):
                bad |= np.hypot(x - ob.centre[0], y - ob.centre[1]) < ob.radius
            else:
                bad |= (x > ob.xmin) & (x < ob.xmax) & (y > ob.ymin) & (y < ob.ymax)
        hit = np.flatnonzero(bad)
        return int(hit[0]) if hit.size else -1


def accuracy_field() -> Field:
    """The accuracy-test field of paper Figure 7 (reference-parameters.md)."""
    return Field(
        xmin=-10.0,
        xmax=130.0,
        ymin=-20.0,
        ymax=100.0,
        images=(
            Image((55.0, -20.0), (65.0, -20.0), "bottom"),
            Image((55.0, 100.0), (65.0, 100.0), "top"),
        ),
        name="accuracy",
    )


def freight_frenzy_field() -> Field:
    """The FTC Freight Frenzy half field of paper Figure 11 (reference-parameters.md)."""
    half = 5.56 / 2.0
    return Field(
        xmin=0.0,
        xmax=72.0,
        ymin=0.0,
        ymax=144.0,
        images=(
            Image((30.5, 0.0), (41.5, 0.0), "bottom"),
            Image((0.0, 78.5), (0.0, 89.5), "left"),
        ),
        obstacles=(
            CircleObstacle((48.0, 60.0), 9.0, "shipping hub"),
            RectObstacle(13.7, 72.0, 96.0 - 2.78, 96.0 + 2.78, "barrier (horizontal)"),
            RectObstacle(
                48.0 - half, 48.0 + half, 96.0 + 2.78, 144.0 - 13.75, "barrier (vertical)"
            ),
        ),
        name="freight_frenzy",
    )


#: The inside of an FTC field's walls (in): 12 ft less the walls, as the SDK places the
#: wall tags 70.25 in from the centre.
FTC_HALF = 70.5


def _ftc_field(season: str) -> Field:
    """A full FTC field (the FTC field frame: origin at the centre) with season's tags
    (:data:`ftc_gym.apriltags.TAG_LIBRARIES`). Its structures (goals, backdrops,
    submersible) are not obstacles here: their footprints are not in the SDK."""
    h = FTC_HALF
    return Field(xmin=-h, xmax=h, ymin=-h, ymax=h, tags=tag_library(season), name=season)


def decode_field() -> Field:
    """DECODE (2025-26): the goal tags 20 and 24 in the -X corners (the obelisk's tags
    give no fix)."""
    return _ftc_field("decode")


def into_the_deep_field() -> Field:
    """INTO THE DEEP (2024-25): tags 11-16, two on each side wall and one on each
    alliance wall."""
    return _ftc_field("into_the_deep")


def centerstage_field() -> Field:
    """CENTERSTAGE (2023-24): the backdrop tags 1-6 near +X and the audience wall's 7-10."""
    return _ftc_field("centerstage")


FIELD_PRESETS = {
    "accuracy": accuracy_field,
    "freight_frenzy": freight_frenzy_field,
    "decode": decode_field,
    "into_the_deep": into_the_deep_field,
    "centerstage": centerstage_field,
}


def get_field(field_or_name: Field | str | dict[str, Any]) -> Field:
    """A :class:`Field` itself, the preset of that name (``"accuracy"``,
    ``"freight_frenzy"``, and the AprilTag fields ``"decode"``, ``"into_the_deep"``,
    ``"centerstage"``), or a field from a dict of its settings (images and obstacles
    as dicts too, as ``dataclasses.asdict`` and JSON give them)."""
    if isinstance(field_or_name, Field):
        return field_or_name
    if isinstance(field_or_name, dict):
        return from_dict(Field, field_or_name, "field")
    if isinstance(field_or_name, str) and field_or_name in FIELD_PRESETS:
        return FIELD_PRESETS[field_or_name]()
    raise ValueError(
        f"field must be a Field, a dict of its settings or one of {sorted(FIELD_PRESETS)}, "
        f"got {field_or_name!r}"
    )
