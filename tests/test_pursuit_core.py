"""The C pure pursuit (``ftc_gym/_core/pursuit.c`` through ``ftc_gym._ftc_core.Pursuit``).

Bit-identity: seeded closed-loop scenarios (every preset and a plain waypoint list, each
with five controller settings) drive eight robots of different kinds (followers, noisy
and off-path followers, random poses near and far from the path, NaN poses, jumps) and
digest the wheel commands and the controller state after every step. The digests in
``tests/golden/pursuit.npz`` were recorded from the numba kernel the C one replaced,
after this file had checked the C commands and state against numba's, bit for bit, after
every step of every scenario (the numba kernel left the package after that). They were
re-recorded once, unchanged kernel, when the wheel mix stopped depending on the CPU's BLAS
(``np.linalg.pinv``'s last bits differed between AVX-512 and AVX2 machines). Regenerate
only when a change is meant to alter results:
``.venv/bin/python tests/test_pursuit_core.py --write``.
"""

from __future__ import annotations

import hashlib
import math
import sys
import zlib
from collections.abc import Callable
from pathlib import Path as FsPath

import numpy as np
import pytest
from conftest import bits

from ftc_gym import _ftc_core
from ftc_gym.agents.pid import PIDGains
from ftc_gym.agents.pure_pursuit import (
    CTRL_DTYPE,
    PARAMS_DTYPE,
    PurePursuit,
    PurePursuitConfig,
    pursuit_params,
)
from ftc_gym.config import RobotGeometry
from ftc_gym.kinematics import turn_rate_per_rim_speed, wheel_matrix, wheel_mix
from ftc_gym.paths import Path, get_path

GOLDEN = FsPath(__file__).parent / "golden" / "pursuit.npz"
GEOM = RobotGeometry()

PATHS: dict[str, object] = {
    "accuracy": "accuracy",
    "cycle": "cycle",
    # a plain waypoint list, some headings given (rad), the rest face the travel
    "list": [(0.0, 0.0), (30.0, 0.0, 0.5), (30.0, 30.0), (10.0, 45.0, math.pi), (40.0, 60.0)],
}
STEPS = {"accuracy": 500, "cycle": 1500, "list": 400}  # the followers reach the end
_PID = {
    "x_gains": PIDGains(5.0, 0.002, 1.5),
    "y_gains": PIDGains(4.0, 0.003, 2.0),
    "theta_gains": PIDGains(15.0, 0.004, 4.0),
}
CONFIGS = {
    "default": PurePursuitConfig(),
    "ahead0_nowrap": PurePursuitConfig(segments_ahead=0, wrap_heading=False),
    "ahead5_pid": PurePursuitConfig(segments_ahead=5, **_PID),
    "reference": PurePursuitConfig(reference_search=True),
    "reference_nowrap_pid": PurePursuitConfig(
        follow_radius=6.0, wrap_heading=False, reference_search=True, **_PID
    ),
}
SCENARIOS = [f"{p}.{c}" for p in PATHS for c in CONFIGS]

N = 8  # robots: see drive()
FOLLOWERS = (0, 1, 2, 5, 6)  # robots that drive with their commands (the rest jump around)
DT = 0.04  # s per step of the robots' kinematics
MARK_EVERY = 25  # steps per recorded digest


def ctrl_rows(ctrl: np.ndarray) -> np.ndarray:
    """The C controller states ``(N,)`` as the numba kernel's rows ``(N, 12)``: segment,
    hold, target arc length, then [integral, previous error, has previous] of the x, y
    and heading PIDs."""
    r = np.empty((ctrl.shape[0], 12))
    r[:, 0] = ctrl["segment"]
    r[:, 1] = ctrl["hold"]
    r[:, 2] = ctrl["target_s"]
    r[:, 3::3] = ctrl["pid_integral"]
    r[:, 4::3] = ctrl["pid_prev"]
    r[:, 5::3] = ctrl["pid_has_prev"]
    return r


Stepper = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def c_stepper(path: object, cfg: PurePursuitConfig, n: int = N) -> Stepper:
    """The C kernel as PurePursuit packs it: poses (n, 3) -> (commands, state rows)."""
    pp = PurePursuit(path, cfg, GEOM, n_envs=n)

    def step(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pp._poses[:] = poses
        pp._kernel.step()
        return pp._out.copy(), ctrl_rows(pp._ctrl)

    return step


def drive(step: Stepper, scenario: str, on_step: Callable | None = None) -> dict:
    """Run one scenario through ``step``; the digests every MARK_EVERY steps.

    Robots: 0 follows the path from its start; 1 too, reporting a noisy pose; 2 starts
    10 in off the path; 3 reports uniform random poses over the path's bounding box + 20
    in (headings in [-20, 20] rad); 4 random poses within 1.5 radii of a random path
    point; 5 a follower whose pose is NaN or +-inf every 7th step; 6 a follower that
    jumps up to 15 in every 97th step (a camera fix); 7 random poses up to 1000 in away.
    Non-finite poses must give zero commands and leave that robot's state alone.
    """
    path_name, cfg_name = scenario.split(".")
    path = get_path(PATHS[path_name])
    r = CONFIGS[cfg_name].follow_radius
    rng = np.random.default_rng(zlib.crc32(scenario.encode()))
    pts = path.points
    lo = pts.min(axis=0) - 20.0
    span = pts.max(axis=0) + 20.0 - lo
    m = wheel_matrix(GEOM)
    maxw = GEOM.max_wheel_speed
    truth = np.tile(np.array(path.start, dtype=np.float64), (N, 1))
    truth[2] += [10.0, -8.0, 1.0]
    h = hashlib.sha256()
    marks = []
    rows = None
    for k in range(STEPS[path_name]):
        u = rng.random((N, 4))
        poses = truth.copy()
        poses[1] += (u[1, :3] - 0.5) * [1.0, 1.0, 0.1]
        poses[3, :2] = lo + span * u[3, :2]
        poses[3, 2] = -20.0 + 40.0 * u[3, 2]
        j = int(u[4, 0] * (len(pts) - 1))
        a = pts[j] + u[4, 1] * (pts[j + 1] - pts[j])
        poses[4, :2] = a + 3.0 * r * (u[4, 2:] - 0.5)
        poses[4, 2] = 2.0 * math.pi * (u[4, 0] - 0.5)
        bad = k % 7 == 3
        if bad:
            poses[5, k % 3] = (np.nan, np.inf, -np.inf)[(k // 7) % 3]
        if k % 97 == 50:
            truth[6, :2] += 30.0 * (u[6, :2] - 0.5)
            poses[6] = truth[6]
        poses[7, :2] = 2000.0 * (u[7, :2] - 0.5)
        poses[7, 2] = u[7, 2]
        before = rows
        out, rows = step(poses)
        if bad:  # robot 5: zero commands, state untouched
            assert np.array_equal(bits(out[5]), bits(np.zeros(4)))
            if before is not None:
                assert np.array_equal(bits(rows[5]), bits(before[5]))
        if on_step is not None:
            on_step(k, poses, out, rows)
        h.update(bits(out).tobytes())
        h.update(bits(rows).tobytes())
        if (k + 1) % MARK_EVERY == 0:
            marks.append(int.from_bytes(h.digest()[:8], "little"))
        # the followers drive with their commands (body velocity of eq. 23, no dynamics)
        wheels = out * maxw
        for i in FOLLOWERS:
            w = wheels[i]
            vx = m[0, 0] * w[0] + m[0, 1] * w[1] + m[0, 2] * w[2] + m[0, 3] * w[3]
            vy = m[1, 0] * w[0] + m[1, 1] * w[1] + m[1, 2] * w[2] + m[1, 3] * w[3]
            om = m[2, 0] * w[0] + m[2, 1] * w[1] + m[2, 2] * w[2] + m[2, 3] * w[3]
            c, s = math.cos(truth[i, 2]), math.sin(truth[i, 2])
            truth[i, 0] += DT * (c * vx - s * vy)
            truth[i, 1] += DT * (s * vx + c * vy)
            truth[i, 2] += DT * om
    return {"marks": np.array(marks, dtype=np.uint64), "rows": rows, "truth": truth}


#: Configurations whose plain follower reaches the path's end in STEPS. With
#: segments_ahead=0 it never leaves the first segment: r short of its end the circle's
#: forward crossing lies past it, the only one in the window is behind the robot, and
#: the robot dithers there (the numba kernel did the same).
REACH_END = [c for c in CONFIGS if c != "ahead0_nowrap"]


def check_coverage(scenario: str, res: dict) -> None:
    """The scenario did what it is for: the plain follower reached the path's end and
    holds it (where it can)."""
    path_name, cfg_name = scenario.split(".")
    rows = res["rows"]
    path = get_path(PATHS[path_name])
    if cfg_name not in REACH_END:
        assert rows[0, 1] == 0.0 and rows[0, 0] == 0.0, scenario
        return
    assert rows[0, 1] == 1.0, f"{scenario}: robot 0 never reached the path's end"
    assert math.dist(res["truth"][0, :2], path.end) < 2.0, scenario
    assert rows[0, 0] == len(path.points) - 2, scenario


# --- bit-identity --------------------------------------------------------------------


@pytest.fixture(scope="module")
def golden() -> dict[str, np.ndarray]:
    with np.load(GOLDEN) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_golden_digests(scenario: str, golden: dict[str, np.ndarray]) -> None:
    path_name, cfg_name = scenario.split(".")
    res = drive(c_stepper(PATHS[path_name], CONFIGS[cfg_name]), scenario)
    check_coverage(scenario, res)
    want = golden[scenario]
    got = res["marks"]
    assert got.shape == want.shape, scenario
    if not np.array_equal(got, want):
        k = int(np.flatnonzero(got != want)[0])
        pytest.fail(
            f"{scenario}: commands/state differ from the recorded numba results "
            f"within steps {k * MARK_EVERY}..{(k + 1) * MARK_EVERY - 1}"
        )


def test_golden_covers_every_scenario(golden: dict[str, np.ndarray]) -> None:
    assert sorted(golden) == sorted(SCENARIOS)
    assert all(g.dtype == np.uint64 and g.size > 10 for g in golden.values())


def test_batch_equals_robots_one_by_one() -> None:
    """A robot's commands and state do not depend on the others in the batch."""
    scenario = "accuracy.ahead5_pid"
    path, cfg = PATHS["accuracy"], CONFIGS["ahead5_pid"]
    singles = [c_stepper(path, cfg, n=1) for _ in range(N)]

    def one_by_one(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        res = [s(poses[i : i + 1]) for i, s in enumerate(singles)]
        return np.concatenate([r[0] for r in res]), np.concatenate([r[1] for r in res])

    got = drive(one_by_one, scenario)["marks"]
    want = drive(c_stepper(path, cfg), scenario)["marks"]
    np.testing.assert_array_equal(got, want)


# --- behaviour the golden cannot explain -------------------------------------------------


def straight_kernel(cfg: PurePursuitConfig, n: int = 1) -> PurePursuit:
    return PurePursuit(Path(((0.0, 0.0), (20.0, 0.0), (40.0, 0.0))), cfg, GEOM, n_envs=n)


def test_c_writes_the_state_numpy_reads() -> None:
    """One step from rest on a straight path along x at the origin: the target is the
    circle's crossing (r, 0), the PIDs saw the errors (r, 0, 0)."""
    pp = straight_kernel(PurePursuitConfig(follow_radius=4.0))
    pp._poses[:] = [[0.0, 0.0, 0.0]]
    pp._kernel.step()
    c = pp._ctrl[0]
    assert (c["segment"], c["hold"], c["target_s"]) == (0, 0, 4.0)
    assert c["pid_prev"].tolist() == [4.0, 0.0, 0.0]
    assert c["pid_integral"].tolist() == [4.0, 0.0, 0.0]
    assert c["pid_has_prev"].tolist() == [1, 1, 1]
    body = wheel_matrix(GEOM) @ (pp._out[0] * GEOM.max_wheel_speed)
    np.testing.assert_allclose(body, [5.0 * 4.0, 0.0, 0.0], atol=1e-12)


def test_nan_pose_gives_zero_and_leaves_state_alone() -> None:
    pp = straight_kernel(PurePursuitConfig(x_gains=PIDGains(5.0, 0.1, 1.0)), n=3)
    pp._poses[:] = [[0.0, 0.5, 0.1], [3.0, -1.0, 0.0], [8.0, 1.0, -0.2]]
    pp._kernel.step()
    before = pp._ctrl.copy()
    for bad in (np.nan, np.inf, -np.inf):
        for j in range(3):
            pp._poses[:] = [[0.5, 0.5, 0.1], [3.0, -1.0, 0.0], [8.5, 1.0, -0.2]]
            pp._poses[1, j] = bad
            pp._kernel.step()
            assert pp._out[1].tolist() == [0.0, 0.0, 0.0, 0.0]
            assert pp._ctrl[1].tobytes() == before[1].tobytes()
            assert np.all(pp._out[[0, 2]] != 0.0)
    assert pp._ctrl[0].tobytes() != before[0].tobytes()  # the others were updated


@pytest.mark.parametrize("reference", [False, True])
def test_hold_at_the_end(reference: bool) -> None:
    """Near the path's end the target becomes the end and stays there (hold); at the end
    pose the commands are zero."""
    pp = straight_kernel(PurePursuitConfig(reference_search=reference))
    if not reference:  # the window: on the last segment, the target 4 in short of the end
        pp._ctrl[0]["segment"] = 1
        pp._ctrl[0]["target_s"] = 36.0
    pp._poses[:] = [[38.0, 0.3, 0.0]]  # the circle crosses the path only beyond its end
    pp._kernel.step()
    assert (pp._ctrl[0]["hold"], pp._ctrl[0]["segment"]) == (1, 1)
    for pose in ([40.0, 0.0, 0.0], [30.0, 3.0, 0.2]):  # still the end, even from behind
        pp._poses[:] = [pose]
        pp._kernel.step()
        assert pp._ctrl[0]["hold"] == 1
    pp._ctrl[:] = np.zeros((), dtype=CTRL_DTYPE)
    pp._ctrl[0]["hold"] = 1
    pp._poses[:] = [[40.0, 0.0, 0.0]]
    pp._kernel.step()
    assert pp._out[0].tolist() == [0.0, 0.0, 0.0, 0.0]


def test_a_tie_at_a_vertex_goes_to_the_later_segment() -> None:
    """The circle through a vertex crosses both segments there (t = 1 and t = 0, the same
    arc length): the later segment wins, and its end's heading is the target heading."""
    path = Path(((0.0, 0.0), (20.0, 0.0, 0.3), (40.0, 0.0, -0.3)))
    pp = PurePursuit(path, PurePursuitConfig(follow_radius=4.0), GEOM)
    pp._ctrl[0]["target_s"] = 16.0
    pp._poses[:] = [[16.0, 0.0, 0.0]]
    pp._kernel.step()
    c = pp._ctrl[0]
    assert (c["segment"], c["target_s"]) == (1, 20.0)
    assert c["pid_prev"].tolist() == [4.0, 0.0, -0.3]


@pytest.mark.parametrize("short, holds", [(0.1002, False), (0.0998, True)])
def test_reference_search_holds_within_a_tenth_of_an_inch(short: float, holds: bool) -> None:
    pp = straight_kernel(PurePursuitConfig(follow_radius=4.0, reference_search=True))
    pp._poses[:] = [[40.0 - 4.0 - short, 0.0, 0.0]]  # the target `short` before the end
    pp._kernel.step()
    assert pp._ctrl[0]["hold"] == int(holds)
    assert pp._ctrl[0]["pid_prev"][0] == pytest.approx(4.0 + (short if holds else 0.0))


# --- layout and argument checks ------------------------------------------------------------

KIND = {"f": np.float64, "i": np.int64, "u": np.uint64}


@pytest.mark.parametrize(
    "name, dt", [("ftc_pursuit_params", PARAMS_DTYPE), ("ftc_pursuit", CTRL_DTYPE)]
)
def test_dtypes_are_the_compiled_layout(name: str, dt: np.dtype) -> None:
    size, fields = _ftc_core.layout()[name]
    assert dt is _ftc_core.DTYPES[name]
    assert dt.itemsize == size
    assert list(dt.names) == [f[0] for f in fields]
    for fname, offset, fsize, kind, shape in fields:
        sub, off = dt.fields[fname][:2]
        assert (off, sub.itemsize, sub.shape, sub.base) == (
            offset,
            fsize,
            shape,
            np.dtype(KIND[kind]),
        ), fname
    spans = sorted((f[1], f[1] + f[2]) for f in fields)  # every byte in exactly one field
    assert spans[0][0] == 0 and spans[-1][1] == size
    assert all(a[1] == b[0] for a, b in zip(spans, spans[1:], strict=False))
    expected = {
        "ftc_pursuit_params": {"gains": (3, 3), "wheel_mix": (4, 3)},
        "ftc_pursuit": {"pid_integral": (3,), "pid_prev": (3,), "pid_has_prev": (3,)},
    }[name]
    for fname, shape in expected.items():
        assert dt.fields[fname][0].shape == shape


def test_pursuit_params_packing() -> None:
    cfg = CONFIGS["reference_nowrap_pid"]
    p = pursuit_params("accuracy", cfg, GEOM)
    assert p.shape == () and p.dtype == PARAMS_DTYPE
    assert int(p["n_path_points"]) == len(get_path("accuracy").points)
    assert (int(p["segments_ahead"]), int(p["wrap_heading"]), int(p["reference_search"])) == (
        2,
        0,
        1,
    )
    assert float(p["radius"]) == 6.0
    assert p["gains"].tolist() == [[5.0, 0.002, 1.5], [4.0, 0.003, 2.0], [15.0, 0.004, 4.0]]
    assert float(p["max_wheel_speed"]) == GEOM.max_wheel_speed
    assert float(p["turn_rate"]) == turn_rate_per_rim_speed(GEOM)
    assert np.array_equal(p["wheel_mix"], wheel_mix(GEOM))


def _args(n: int = 2) -> dict[str, np.ndarray]:
    pp = PurePursuit("accuracy", n_envs=n)
    return {
        "params": pp._params.copy(),
        "path": pp._path.copy(),
        "headings": pp._headings.copy(),
        "ctrl": np.zeros(n, dtype=CTRL_DTYPE),
        "poses": np.zeros((n, 3)),
        "out": np.zeros((n, 4)),
    }


def _with(field: str, value: object) -> dict[str, np.ndarray]:
    a = _args()
    a["params"] = a["params"].copy()
    a["params"][field] = value
    return a


def _readonly(a: np.ndarray) -> np.ndarray:
    a = a.copy()
    a.setflags(write=False)
    return a


BAD_ARGS = [
    # (what to change, exception, the argument the message names)
    ("params", lambda a: np.zeros(1, dtype=CTRL_DTYPE), TypeError, "params"),
    ("params", lambda a: np.zeros(2, dtype=PARAMS_DTYPE), ValueError, "params"),
    ("path", lambda a: a["path"][:-1].copy(), ValueError, "path"),
    ("path", lambda a: np.zeros((len(a["path"]), 3)), TypeError, "path"),
    ("headings", lambda a: a["headings"][:-1].copy(), ValueError, "headings"),
    ("headings", lambda a: a["headings"].astype(np.float32), TypeError, "headings"),
    ("headings", lambda a: np.repeat(a["headings"], 2)[::2], ValueError, "headings"),
    ("ctrl", lambda a: np.zeros((2, 12)), TypeError, "ctrl"),
    ("ctrl", lambda a: np.zeros((2, 1), dtype=CTRL_DTYPE), ValueError, "ctrl"),
    ("ctrl", lambda a: _readonly(a["ctrl"]), ValueError, "ctrl"),
    ("poses", lambda a: np.zeros((3, 3)), ValueError, "poses"),
    ("poses", lambda a: np.zeros((2, 2)), ValueError, "poses"),
    ("poses", lambda a: np.zeros((2, 3), dtype=np.float32), TypeError, "poses"),
    ("poses", lambda a: np.zeros((2, 3)).tolist(), TypeError, "poses"),
    ("out", lambda a: np.zeros((2, 3)), ValueError, "out"),
    ("out", lambda a: _readonly(a["out"]), ValueError, "out"),
    ("out", lambda a: np.zeros((4, 2)).T, ValueError, "out"),
]


@pytest.mark.parametrize("arg, make, exc, named", BAD_ARGS)
def test_arrays_are_checked(arg: str, make: Callable, exc: type, named: str) -> None:
    a = _args()
    a[arg] = make(a)
    with pytest.raises(exc, match=named):
        _ftc_core.Pursuit(**a)


@pytest.mark.parametrize(
    "field, value",
    [
        ("n_path_points", 1),
        ("segments_ahead", -1),
        ("wrap_heading", 2),
        ("reference_search", -1),
        ("radius", 0.0),
        ("radius", np.nan),
        ("radius", np.inf),
        ("max_wheel_speed", 0.0),
        ("max_wheel_speed", np.nan),
    ],
)
def test_params_are_checked(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=f"params.{field}"):
        _ftc_core.Pursuit(**_with(field, value))


def test_n_path_points_must_match_the_arrays() -> None:
    a = _with("n_path_points", len(_args()["path"]) - 1)
    with pytest.raises(ValueError, match="path"):
        _ftc_core.Pursuit(**a)


def test_a_segment_off_the_path_is_refused() -> None:
    a = _args()
    k = _ftc_core.Pursuit(**a)
    nseg = len(a["path"]) - 1
    for bad in (-1, nseg, nseg + 5):
        a["ctrl"]["segment"] = [0, bad]
        before = a["ctrl"].copy()
        with pytest.raises(ValueError, match=r"ctrl\[1\].segment"):
            k.step()
        assert a["ctrl"].tobytes() == before.tobytes()
        assert not a["out"].any()  # nothing was written
    a["ctrl"]["segment"] = [0, nseg - 1]
    k.step()
    assert a["out"].any()


def write_golden() -> None:
    """Record the digests of every scenario from the C kernel."""
    out = {}
    for s in SCENARIOS:
        p, c = s.split(".")
        res = drive(c_stepper(PATHS[p], CONFIGS[c]), s)
        check_coverage(s, res)
        out[s] = res["marks"]
        print(s, len(res["marks"]), "digests")
    GOLDEN.parent.mkdir(exist_ok=True)
    np.savez_compressed(GOLDEN, **out)
    print("wrote", GOLDEN)


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit(f"usage: {sys.argv[0]} --write  (records {GOLDEN})")
    write_golden()
