"""The C core's simulation layer (``ftc_gym/_core``), bit for bit as the numba kernels.

The structs' dtypes must agree with the compiled layout, and one C step of a batch must
give bit-identical truth, wheel speeds, packets, image indices, task values and noise
stream states to what the numba control step the C core replaced (and its sensing at a
reset) computed, and so must the pieces (normals, ``wrap_angle``, ``project_on_path``,
``camera_select``, the packed constants). The numba kernels are gone: their results are
SHA-256 digests in ``tests/golden/core.json``, recorded while every bit-for-bit
comparison with them held (``tests/_digest.py``), and each test case checks the digest of
the same C arrays, raw bytes, no tolerance.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.lib.recfunctions as rfn
import pytest
from _digest import Digest, random_start, sampled
from conftest import assert_bits_equal, driving_actions

from ftc_gym import _ftc_core
from ftc_gym.agents.pure_pursuit import CTRL_DTYPE as PURSUIT_DTYPE
from ftc_gym.agents.pure_pursuit import PARAMS_DTYPE as PURSUIT_PARAMS_DTYPE
from ftc_gym.config import Camera, EnvConfig, make_config
from ftc_gym.core import (
    EKF_DTYPE,
    FEATURE_PARAMS_DTYPE,
    FEATURES_DTYPE,
    FILTER_PARAMS_DTYPE,
    HISTORY_DTYPE,
    IMAGE_DTYPE,
    OUTCOME_DTYPE,
    PACKET_DTYPE,
    PARAMS_DTYPE,
    PARTICLE_DTYPE,
    PATH_POINT_DTYPE,
    PF_STATE_DTYPE,
    REWARD_PARAMS_DTYPE,
    ROBOT_DTYPE,
    SCORE_DTYPE,
    TASK_DTYPE,
    CoreModel,
    CoreSimulator,
)
from ftc_gym.errors import NonFiniteAction
from ftc_gym.kinematics import encoder_matrix, wheel_matrix
from ftc_gym.noise import _ZK, _ZW, ZIGGURAT_R, NoiseStreams, ziggurat_tables
from ftc_gym.state import S

DTYPES = {
    "ftc_params": PARAMS_DTYPE,
    "ftc_image": IMAGE_DTYPE,
    "ftc_path_point": PATH_POINT_DTYPE,
    "ftc_robot": ROBOT_DTYPE,
    "ftc_packet": PACKET_DTYPE,
    "ftc_task": TASK_DTYPE,
    "ftc_filter_params": FILTER_PARAMS_DTYPE,
    "ftc_ekf": EKF_DTYPE,
    "ftc_score": SCORE_DTYPE,
    "ftc_feature_params": FEATURE_PARAMS_DTYPE,
    "ftc_features": FEATURES_DTYPE,
    "ftc_reward_params": REWARD_PARAMS_DTYPE,
    "ftc_outcome": OUTCOME_DTYPE,
    "ftc_pursuit_params": PURSUIT_PARAMS_DTYPE,
    "ftc_pursuit": PURSUIT_DTYPE,
    "ftc_particle": PARTICLE_DTYPE,
    "ftc_pf_state": PF_STATE_DTYPE,
    "ftc_hist": HISTORY_DTYPE,
}
KIND = {"f": np.float64, "i": np.int64, "u": np.uint64}

CONFIGS = {
    "accuracy": lambda: EnvConfig(),
    "freight_frenzy_cycle": lambda: make_config(field="freight_frenzy", path="cycle"),
    "camera_always": lambda: EnvConfig(camera=Camera(report="always")),
    "noise_free": lambda: EnvConfig(noise_scale=0.0),
    "camera_off": lambda: EnvConfig(camera=Camera(enabled=False)),
}


# --- layout ---------------------------------------------------------------------------


def test_dtypes_match_the_compiled_layout() -> None:
    layout = _ftc_core.layout()
    assert set(layout) == set(DTYPES)
    for name, (size, fields) in layout.items():
        dt = DTYPES[name]
        assert dt.itemsize == size, name
        assert list(dt.names) == [f[0] for f in fields], name
        for fname, offset, fsize, kind, shape in fields:
            sub, off = dt.fields[fname][:2]
            assert off == offset, f"{name}.{fname}"
            assert sub.itemsize == fsize, f"{name}.{fname}"
            assert sub.shape == shape, f"{name}.{fname}"
            assert sub.base == np.dtype(KIND[kind]), f"{name}.{fname}"
            assert np.dtype(KIND[kind]).itemsize * math.prod(shape) == fsize, f"{name}.{fname}"
        # every byte belongs to exactly one field: a field missing from the layout table
        # (or two overlapping) would leave a hole (or double count)
        spans = sorted((f[1], f[1] + f[2]) for f in fields)
        assert spans[0][0] == 0 and spans[-1][1] == size, name
        assert all(a[1] == b[0] for a, b in zip(spans, spans[1:], strict=False)), name


def test_c_writes_where_numpy_reads() -> None:
    """A value set by name in numpy is the value C uses, and C's outputs land in the
    fields numpy reads: a robot at a known pose and velocity senses its known encoder
    velocities (noise-free), its packet carries its time and wheels."""
    sim = CoreSimulator(EnvConfig(noise_scale=0.0), 2)
    g = sim.config.geometry
    sim.robots["state"][1] = [1.0, 2.0, 0.3, 4.0, -1.5, 0.25]
    sim.robots["wheels"][1] = [1.0, 2.0, 3.0, 4.0]
    sim.robots["tick"][1] = 70
    sim.reset(np.array([False, True]))
    p = sim.packets[1]
    vx, vy, w = 4.0, -1.5, 0.25
    assert p["encoders"].tolist() == [vx - g.W * w, vx + g.W * w, vy - g.D * w]
    assert p["wheels"].tolist() == [1.0, 2.0, 3.0, 4.0]
    assert p["time"] == 70 * sim.config.timing.dt
    assert sim.packets[0]["time"] == 0.0 and sim.packets[0]["image"] == 0  # untouched


def test_ziggurat_tables_match_noise() -> None:
    r, w, k, f = _ftc_core.ziggurat_tables()
    assert r == ZIGGURAT_R
    assert_bits_equal(w, _ZW, "w")
    assert np.array_equal(k, _ZK)


def test_ziggurat_curve_is_the_recipe() -> None:
    """The frozen curve values are exp(-x^2 / 2) of the recipe's edges, to within an ulp
    (the last bit of numpy's exp depends on the CPU)."""
    x, _, f = ziggurat_tables()
    frozen = _ftc_core.ziggurat_tables()[3]
    assert np.all(np.abs(frozen - f) <= np.spacing(f))
    assert np.all(np.diff(frozen) > 0.0) and frozen[-1] == 1.0


# --- the pieces -----------------------------------------------------------------------


def test_normals_bit_identical_to_numba(request: pytest.FixtureRequest) -> None:
    """A million normals per stream, so the tail (p ~ 2.5e-4) and the wedges are hit."""
    ns = NoiseStreams(1)
    ns.reset_robot(0, np.random.default_rng(2024))
    robots = np.zeros(1, dtype=ROBOT_DTYPE)
    robots["rng"][0] = ns.state[0].reshape(3, 4)
    n = 1_000_000
    digest = Digest()
    for stream in range(3):
        c = _ftc_core.draw_normals(robots, 0, stream, n)
        digest.add(f"stream {stream}", c)
        assert np.abs(c).max() > ZIGGURAT_R  # the tail was drawn
    assert not np.array_equal(robots["rng"][0].ravel(), ns.state[0])  # advanced
    digest.add("rng", robots["rng"][0])
    digest.check(request)


def test_wrap_angle_bit_identical(request: pytest.FixtureRequest) -> None:
    rng = np.random.default_rng(3)
    vals = np.concatenate(
        [
            rng.uniform(-20, 20, 20000),
            rng.uniform(-1e6, 1e6, 2000),
            [
                math.pi,
                -math.pi,
                2 * math.pi,
                -2 * math.pi,
                3 * math.pi,
                0.0,
                -0.0,
                1e20,
                -1e20,
                np.nextafter(math.pi, 4),
                np.nextafter(-math.pi, -4),
            ],
        ]
    )
    c = np.array([_ftc_core.wrap_angle(v) for v in vals])
    assert np.all(np.abs(c) <= math.pi)
    digest = Digest()
    digest.add("wrap_angle", c)
    digest.check(request)


@pytest.mark.parametrize("cfg", ["accuracy", "freight_frenzy_cycle"])
def test_project_on_path_bit_identical(cfg: str, request: pytest.FixtureRequest) -> None:
    config = CONFIGS[cfg]()
    m = CoreModel.from_config(config)
    cum = config.path.cumulative_length
    rng = np.random.default_rng(5)
    f = config.field
    out = []
    for _ in range(3000):
        px = rng.uniform(f.xmin - 10, f.xmax + 10)
        py = rng.uniform(f.ymin - 10, f.ymax + 10)
        s_prev = rng.uniform(-5, cum[-1] + 5)
        back, ahead = rng.uniform(0.5, 30, 2)
        c = _ftc_core.project_on_path(m.path, px, py, s_prev, back, ahead)
        out.append(c)
    digest = Digest()
    digest.add("s, d", np.array([c[:2] for c in out], dtype=np.float64))
    digest.add("segment", np.array([c[2] for c in out], dtype=np.int64))
    digest.check(request)


@pytest.mark.parametrize("cfg", ["accuracy", "freight_frenzy_cycle"])
def test_camera_select_bit_identical(cfg: str, request: pytest.FixtureRequest) -> None:
    config = CONFIGS[cfg]()
    m = CoreModel.from_config(config)
    rng = np.random.default_rng(6)
    f = config.field
    seen = 0
    ks, ds = [], []
    for _ in range(5000):
        x, y = rng.uniform(f.xmin, f.xmax), rng.uniform(f.ymin, f.ymax)
        th = rng.uniform(-4, 4)
        k, d = _ftc_core.camera_select(m.params, m.images, x, y, th)
        ks.append(k)
        ds.append(d)
        if k >= 0:
            seen += 1
            assert d >= 0.0
        else:
            assert math.isnan(d)
    assert seen > 100
    digest = Digest()
    ks, ds = np.array(ks, dtype=np.int64), np.array(ds, dtype=np.float64)
    digest.add("image", ks)
    digest.add("distance", ds[ks >= 0])  # NaN elsewhere, asserted above
    digest.check(request)


@pytest.mark.parametrize("cfg", sorted(CONFIGS))
def test_params_match_simmodel(cfg: str, request: pytest.FixtureRequest) -> None:
    """The packed world constants, byte for byte as ``SimModel`` packed them, and the
    config's numbers where they are packed as they are."""
    config = CONFIGS[cfg]()
    c = CoreModel.from_config(config)
    check_params_against_config(c, config)
    digest = Digest()
    packed = {"params": simmodel_fields(c.params), "images": c.images, "path": c.path}
    for name, a in packed.items():  # the packed structs, byte for byte
        digest.add(name, a)
    digest.check(request)


#: ``ftc_params`` fields added after ``SimModel`` (at the struct's end): packed from the
#: config and checked by :func:`check_params_against_config`, outside the digest.
NEW_PARAMS_FIELDS = (
    "camera_dropout",
    "camera_rate",
    "camera_latency",
    "camera_outlier",
    "outlier_position",
    "outlier_heading",
    "camera_mounted",
    "camera_mount",
    "tag_camera",
    "camera_height",
    "camera_pitch",
    "half_vfov",
    "tag_range",
    "tag_max_angle",
    "tag_sd_position",
    "tag_sd_heading",
    "tag_sd_distance",
    "n_obstacles",
    "obstacle_kind",
    "obstacle",
)


def simmodel_fields(p: np.ndarray) -> np.ndarray:
    """The params struct as ``SimModel`` packed it: its fields only, packed (the same
    bytes, dtype and field names the digest was recorded from)."""
    names = [n for n in p.dtype.names if n not in NEW_PARAMS_FIELDS]
    assert list(p.dtype.names) == names + list(NEW_PARAMS_FIELDS)  # new fields at the end
    return rfn.repack_fields(p[names])


def check_params_against_config(c: CoreModel, config: EnvConfig) -> None:
    """The packed values that are the config's numbers as they are."""
    p = c.params
    assert p["dt"] == config.timing.dt and p["substeps"] == config.timing.substeps
    assert p["max_wheel_speed"] == config.geometry.max_wheel_speed
    assert (p["xmin"], p["xmax"], p["ymin"], p["ymax"]) == tuple(config.field.bounds)
    assert p["camera_enabled"] == config.camera.enabled
    assert p["camera_always"] == (config.camera.report == "always")
    assert p["camera_dropout"] == config.camera.dropout
    assert p["camera_rate"] == (0.0 if config.camera.rate is None else config.camera.rate)
    assert p["camera_latency"] == round(config.camera.latency / config.timing.dt)
    assert p["camera_outlier"] == config.camera.outlier_rate
    assert (p["outlier_position"], p["outlier_heading"]) == config.camera.outlier_size
    assert tuple(p["camera_mount"]) == config.camera.mount
    assert p["camera_mounted"] == any(config.camera.mount)
    assert p["half_fov"] == config.camera.half_fov
    assert p["goal_tolerance"] == config.goal_tolerance
    assert p["progress_window"] == config.progress_window
    k = config.noise_scale  # multiplies the variances (eq. 26, 32)
    assert p["std_vel"] == math.sqrt(k * config.process_noise.velocity_var)
    assert p["encoder_slope"] == k * config.encoder_noise.slope
    assert p["camera_floor"] == k * config.camera.floor
    assert_bits_equal(p["wheel_matrix"], wheel_matrix(config.geometry), "wheel_matrix")
    assert_bits_equal(p["encoder_matrix"], encoder_matrix(config.geometry), "encoder_matrix")
    assert p["n_images"] == len(c.images) and p["n_path_points"] == len(c.path)
    im = np.stack([c.images[k] for k in ("x1", "y1", "x2", "y2")], axis=-1)
    assert_bits_equal(im, config.field.images_array, "images")
    assert_bits_equal(np.stack([c.path["x"], c.path["y"]], axis=-1), config.path.points, "path")
    assert_bits_equal(c.path["s"], config.path.cumulative_length, "path s")


# --- the batched step, as control_step / sense computed it ----------------------------

#: the C outputs the digest covers (numba's ``control_step`` computed them all)
ROBOT_FIELDS = ("state", "wheels", "rng", "tick")
PACKET_FIELDS = ("wheels", "encoders", "camera", "camera_valid", "image", "time", "camera_time")
TASK_FIELDS = (
    "progress",
    "cross_track",
    "distance_to_goal",
    "progress_delta",
    "reached_goal",
    "off_field",
)


class Batch:
    """N robots in the C core, started at random (as the numba comparison started them)."""

    def __init__(self, config: EnvConfig, n: int, seed: int) -> None:
        self.config = config
        self.n = n
        self.sim = CoreSimulator(config, n)
        self.rng = np.random.default_rng(seed)
        self.start(np.ones(n, dtype=np.bool_))

    def start(self, select: np.ndarray) -> None:
        """Random starts for the robots where ``select``: a quarter at the path's start, a
        quarter at its end (they reach the goal), the rest anywhere on the field."""
        for i in np.flatnonzero(select):
            state, progress = random_start(int(i), self.config, self.rng)
            self.sim.start_robot(int(i), state, progress, self.rng)
        self.sim.reset(select)

    def record(self, digest: Digest, sample: bool) -> None:
        """The C outputs, into ``digest``."""
        r, p, t = self.sim.robots, self.sim.packets, self.sim.tasks
        for name in ROBOT_FIELDS:
            digest.add(name, r[name], sample)
        for name in PACKET_FIELDS:
            digest.add(f"packet {name}", p[name], sample)
        for name in TASK_FIELDS:
            digest.add(name, t[name], sample)

    def check(self, what: str, reset: np.ndarray | None = None) -> None:
        """What the outputs must satisfy among themselves; ``reset``: the robots just
        (re)started."""
        r, p, t = self.sim.robots, self.sim.packets, self.sim.tasks
        assert_bits_equal(p["wheels"], r["wheels"], f"{what}: packet wheels")
        time = r["tick"] * self.config.timing.dt
        assert_bits_equal(p["time"], time, f"{what}: time")
        assert_bits_equal(
            p["camera_time"], np.where(p["camera_valid"] == 1, time, 0.0), f"{what}: camera time"
        )
        if reset is not None:
            # at a reset the core measures the goal distance as the step does,
            # sqrt(gx^2 + gy^2) (numba's task_at_reset used math.hypot: 1 ulp apart for
            # ~0.6 % of poses)
            g = np.asarray(self.config.path.end)
            gx = g[0] - r["state"][:, S.X]
            gy = g[1] - r["state"][:, S.Y]
            assert_bits_equal(
                t["distance_to_goal"][reset],
                np.sqrt(gx * gx + gy * gy)[reset],
                f"{what}: goal distance at reset",
            )
            assert np.all(t["progress_delta"][reset] == 0), what
            assert np.all(t["reached_goal"][reset] == 0), what
            assert np.all(t["off_field"][reset] == 0), what


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("workload", ["random", "driving"])
@pytest.mark.parametrize("cfg", sorted(CONFIGS))
def test_step_bit_identical_to_control_step(
    cfg: str, workload: str, seed: int, request: pytest.FixtureRequest
) -> None:
    n, steps = 64, 300
    batch = Batch(CONFIGS[cfg](), n, seed)
    digest = Digest()
    batch.check("reset", np.ones(n, dtype=np.bool_))
    batch.record(digest, True)
    act_rng = np.random.default_rng(100 + seed)
    valid = off = reached = 0
    for k in range(steps):
        if workload == "random":
            a = act_rng.uniform(-1.3, 1.3, (n, 4))
        else:
            a = driving_actions(k, n)
        batch.sim.step(a)
        batch.check(f"step {k}")
        batch.record(digest, sampled(k, steps))
        valid += int(batch.sim.packets["camera_valid"].sum())
        off += int(batch.sim.tasks["off_field"].sum())
        reached += int(batch.sim.tasks["reached_goal"].sum())
        if k == steps // 2:  # re-start a third of the robots mid-run, as autoreset does
            sel = np.arange(n) % 3 == 0
            batch.start(sel)
            batch.check(f"restart at step {k}", sel)
            batch.record(digest, True)
    # the run exercised what it compares: camera fixes, leaving the field, the goal
    camera = CONFIGS[cfg]().camera
    assert (valid > 100) == camera.enabled
    assert off > 0 and reached > 0
    digest.check(request)


def test_non_finite_action_changes_nothing() -> None:
    sim = Batch(EnvConfig(), 8, 9).sim
    before = (sim.robots.copy(), sim.packets.copy(), sim.tasks.copy())
    a = np.zeros((8, 4))
    a[5, 2] = np.nan
    a[6, 0] = np.inf
    with pytest.raises(ValueError, match=r"actions\[5\] must be finite"):
        sim.step(a)
    for x, y in zip(before, (sim.robots, sim.packets, sim.tasks), strict=True):
        assert x.tobytes() == y.tobytes()


# --- the binding's checks -------------------------------------------------------------


def test_binding_rejects_bad_arrays() -> None:
    m = CoreModel.from_config(EnvConfig())
    n = 4
    robots = np.zeros(n, dtype=ROBOT_DTYPE)
    packets = np.zeros(n, dtype=PACKET_DTYPE)
    tasks = np.zeros(n, dtype=TASK_DTYPE)
    actions = np.zeros((n, 4))
    args = [m.params, m.images, m.path, robots, packets, tasks, actions]
    assert _ftc_core.step(*args) is None  # stepped
    nan = actions.copy()
    nan[2, 1] = np.nan
    with pytest.raises(NonFiniteAction, match=r"actions\[2\] must be finite") as err:
        _ftc_core.step(*args[:6], nan)
    assert err.value.robot == 2
    cases = [
        (3, np.zeros(n, dtype=TASK_DTYPE), TypeError, "robots must have the dtype"),
        (4, np.zeros(n + 1, dtype=PACKET_DTYPE), ValueError, r"packets must have shape \(4,\)"),
        (6, np.zeros((n, 4), dtype=np.float32), TypeError, "actions must be"),
        (6, np.zeros((n, 3)), ValueError, r"actions must have shape \(4, 4\)"),
        (6, np.zeros((4, n)).T, ValueError, "actions must be C-contiguous"),
        (1, m.images[:1], ValueError, r"images must have shape \(2,\)"),
        (2, m.images, TypeError, "path must have the dtype"),
        (0, [1.0], TypeError, "params must be a numpy array"),
        (5, np.zeros(2 * n, dtype=TASK_DTYPE)[::2], ValueError, "tasks must be C-contiguous"),
        (5, np.zeros((n, 1), dtype=TASK_DTYPE), ValueError, r"tasks must have shape \(4,\)"),
    ]
    for pos, bad, exc, msg in cases:
        a = list(args)
        a[pos] = bad
        with pytest.raises(exc, match=msg):
            _ftc_core.step(*a)
    ro = robots.copy()
    ro.setflags(write=False)
    with pytest.raises(ValueError, match="robots must be writeable"):
        _ftc_core.step(m.params, m.images, m.path, ro, packets, tasks, actions)
    p = m.params.copy()
    p["substeps"] = 0
    with pytest.raises(ValueError, match="params.substeps must be >= 1"):
        _ftc_core.step(p, m.images, m.path, robots, packets, tasks, actions)
    with pytest.raises(ValueError, match=r"select must have shape \(4,\)"):
        _ftc_core.reset(
            m.params, m.images, m.path, robots, packets, tasks, np.ones(3, dtype=np.bool_)
        )
    with pytest.raises(ValueError, match="n .robots. must be an int >= 1"):
        CoreSimulator(EnvConfig(), 0)


# --- the outcome (task.c) ---------------------------------------------------------------


def _outcome_reference(
    config: EnvConfig,
    delta: float,
    cross: float,
    reached: bool,
    off: bool,
    tick: int,
    goal_done: bool,
    off_done: bool,
) -> tuple:
    """The rule the envs' reward and ends follow (README "Rewards"), in plain Python:
    ``(reward, terms, reached, off, terminated, truncated, goal_done, off_done, end)``."""
    w = config.reward
    if config.goal_ends_episode:
        goal_done = goal_done or reached
    else:  # the goal pays once
        reached, goal_done = reached and not goal_done, goal_done or reached
    if not config.off_field_ends_episode:  # the penalty is paid once
        off, off_done = off and not off_done, off_done or off
    terms = (
        w.progress * delta,
        -w.cross_track * abs(cross),
        delta * 0.0 - w.time,
        w.goal * reached,
        -w.off_field * off,
    )
    reward = terms[0] + terms[1] + terms[2] + terms[3] + terms[4]
    terminated = (reached and config.goal_ends_episode) or (off and config.off_field_ends_episode)
    truncated = not terminated and tick >= config.timing.episode_ticks
    end = (
        "goal"
        if reached and config.goal_ends_episode
        else "off_field"
        if terminated
        else "time_limit"
        if truncated
        else ""
    )
    return reward, terms, reached, off, terminated, truncated, goal_done, off_done, end


@pytest.mark.parametrize("goal_ends", [True, False])
@pytest.mark.parametrize("off_ends", [True, False])
def test_outcomes_follow_the_reward_rule_over_an_episode(goal_ends: bool, off_ends: bool) -> None:
    """``ftc_outcomes`` over 200 steps of 16 robots with random task states: the reward,
    its terms, the paid-once flags and both ends bit-equal to the plain-Python rule."""
    from ftc_gym.core import END_NAMES, reward_params

    cfg = make_config(
        goal_ends_episode=goal_ends,
        off_field_ends_episode=off_ends,
        reward={"progress": 0.3, "cross_track": 0.02, "goal": 7.0},
    )
    rp = reward_params(cfg)
    n = 16
    rng = np.random.default_rng(3)
    robots = np.zeros(n, dtype=ROBOT_DTYPE)
    tasks = np.zeros(n, dtype=TASK_DTYPE)
    out = np.zeros(n, dtype=OUTCOME_DTYPE)
    flags = [(False, False)] * n
    seen = np.zeros(4, dtype=np.int64)  # steps with: reached, terminated, truncated, off_done
    for k in range(200):
        tasks["progress_delta"] = rng.normal(0, 0.3, n)
        tasks["cross_track"] = rng.normal(0, 2, n)
        tasks["reached_goal"] = rng.random(n) < 0.05
        tasks["off_field"] = rng.random(n) < 0.05
        robots["tick"] = rng.integers(14_000, 16_000, n)  # the limit: 15 000
        _ftc_core.outcomes(rp, robots, tasks, out)
        for i in range(n):
            t = tasks[i]
            ref = _outcome_reference(
                cfg,
                float(t["progress_delta"]),
                float(t["cross_track"]),
                bool(t["reached_goal"]),
                bool(t["off_field"]),
                int(robots["tick"][i]),
                *flags[i],
            )
            reward, terms, reached, off, term, trunc, gd, od, end = ref
            o = out[i]
            assert_bits_equal(o["reward"], reward, f"reward of robot {i} at step {k}")
            assert_bits_equal(o["terms"], np.array(terms, dtype=np.float64), "terms")
            got = (
                o["reached"],
                o["off"],
                o["terminated"],
                o["truncated"],
                o["goal_done"],
                o["off_done"],
            )
            assert tuple(bool(v) for v in got) == (reached, off, term, trunc, gd, od)
            assert END_NAMES[o["end"]] == end
            flags[i] = (gd, od)
        seen += [
            out["reached"].sum(),
            out["terminated"].sum(),
            out["truncated"].sum(),
            out["off_done"].sum(),
        ]
    assert seen[0] > 0 and seen[2] > 0  # every branch was taken
    assert (seen[1] > 0) == (goal_ends or off_ends)
    assert (seen[3] > 0) == (not off_ends)


def test_batch_start_sets_every_field_of_a_start_and_checks_its_arguments() -> None:
    """``Batch.start`` (what ``CoreSimulator.start_robot`` calls): the state, streams and
    progress given, wheels and tick 0, the world's noise model, task and outcome
    cleared, the other robots untouched; a bad index or array is refused."""
    from ftc_gym.core import NOISE_FIELDS, CoreSimulator

    sim = CoreSimulator(make_config(noise_scale=2.0), 3)
    sim.robots.view(np.uint8)[:] = 0xAB  # garbage everywhere
    sim.tasks.view(np.uint8)[:] = 0xAB
    sim.outcomes.view(np.uint8)[:] = 0xAB
    before = sim.robots[[0, 2]].copy()
    state = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    words = np.arange(1, 13, dtype=np.uint64)
    sim.batch.start(1, state, 7.5, words)
    r = sim.robots[1]
    assert_bits_equal(r["state"], state, "state")
    assert_bits_equal(r["wheels"], np.zeros(4), "wheels")
    np.testing.assert_array_equal(r["rng"].ravel(), words)
    assert r["tick"] == 0 and r["own_model"] == 0
    for name in NOISE_FIELDS:
        assert_bits_equal(r[name], sim.model.params[name], name)
    assert sim.tasks[1].tolist() == (7.5, 0.0, 0.0, 0.0, 0, 0)
    assert all(
        v == 0
        for v in rfn.structured_to_unstructured(
            sim.outcomes[["reached", "off", "terminated", "truncated", "goal_done", "off_done"]]
        )[1]
    )
    assert sim.outcomes["reward"][1] == 0.0
    assert sim.robots[[0, 2]].tobytes() == before.tobytes()
    with pytest.raises(IndexError, match="out of range"):
        sim.batch.start(3, state, 0.0, words)
    with pytest.raises(ValueError, match="shape"):
        sim.batch.start(0, state[:5].copy(), 0.0, words)
    with pytest.raises(TypeError, match="uint64"):
        sim.batch.start(0, state, 0.0, words.astype(np.int64))


def test_score_summary_equals_the_readable_metrics() -> None:
    """``ftc_score_summary`` (the envs' episode metrics) against
    ``metrics.summarize_batch`` (the readable statement) on random scores, with zero
    steps, no updates and NaN NEES among them: bit for bit; unselected robots zero."""
    from ftc_gym.config import FilterConfig
    from ftc_gym.core import CoreSimulator, score_accumulators
    from ftc_gym.estimation.localization import Localization
    from ftc_gym.estimation.metrics import METRIC_NAMES, summarize_batch

    n = 64
    loc = Localization(CoreSimulator(EnvConfig(), n), FilterConfig())
    sc = loc.score
    rng = np.random.default_rng(11)
    for name in ("error", "sq_error", "distance", "nees_sum", "nis_sum"):
        sc[name] = rng.exponential(3.0, sc[name].shape) * rng.choice(
            [0, 1, 1e-300, 1e12], sc[name].shape
        )
    sc["steps"] = rng.integers(0, 1500, n)
    sc["steps"][::9] = 0  # an episode without a filter step
    sc["fixes"] = np.minimum(rng.integers(0, 1500, n), sc["steps"])
    sc["nis_steps"] = rng.integers(0, 3, n) * sc["steps"] // 2
    sc["nees_sum"][::7] = np.nan
    select = rng.random(n) < 0.7
    got = _ftc_core.summaries(loc.assessor, select)
    ref = summarize_batch(score_accumulators(sc), sc["error"])
    assert list(ref) == list(METRIC_NAMES)
    for j, name in enumerate(METRIC_NAMES):
        assert_bits_equal(got[j][select], ref[name][select].astype(np.float64), name)
        assert not got[j][~select].any(), name
    assert (sc["steps"] == 0).any() and (sc["nis_steps"] == 0).any()


def test_camera_select_at_the_edge_of_the_view_decides_as_the_formula() -> None:
    """The core decides "in view" without atan2 when a point is clearly inside or outside
    (sense.c ``in_view``); at the edge of the field of view (bearings hf + delta with
    delta down to 1e-17 rad, headings up to 3e3 rad, fields of view up to 180 degrees) it
    must still agree with the formula (``ftc_gym.sensors.camera_select``) every time."""
    from ftc_gym.sensors import camera_select

    m = CoreModel.from_config(EnvConfig())
    params = m.params.copy()
    params["n_images"] = 1
    rng = np.random.default_rng(21)
    deltas = (0.0, 1e-17, -1e-17, 1e-15, -1e-15, 1e-12, -1e-12, 1e-9, -1e-9, 1e-7, -1e-7)
    agree = inside = 0
    for it in range(2500):
        x, y = rng.uniform(-70, 70, 2)
        th = rng.uniform(-1, 1) * (4.0, 20.0, 1e3, 3e3)[it % 4]
        hf = math.pi / 2 - rng.uniform(0, 1e-4) if it % 5 == 0 else rng.uniform(0, 1.55)
        params["half_fov"] = hf
        for delta in deltas:
            b = rng.choice([-1.0, 1.0]) * (hf + delta)
            bi = rng.uniform(-0.5, 0.5) * hf
            r1, r2 = rng.uniform(1, 100, 2)
            im = np.array(
                [
                    (
                        x + r1 * math.cos(th + b),
                        y + r1 * math.sin(th + b),
                        x + r2 * math.cos(th + bi),
                        y + r2 * math.sin(th + bi),
                    )
                ]
            )
            images = np.zeros(1, dtype=IMAGE_DTYPE)
            images["x1"], images["y1"], images["x2"], images["y2"] = im.T
            got = _ftc_core.camera_select(params, images, x, y, th)
            want = camera_select(x, y, th, im, hf)
            assert got[0] == want[0], (x, y, th, hf, delta)
            if want[0] >= 0:  # the distance by libm's hypot, as the core's (math.hypot
                # is CPython's own and may differ in the last bit)
                cx, cy = 0.5 * (im[0, 0] + im[0, 2]), 0.5 * (im[0, 1] + im[0, 3])
                assert_bits_equal(np.array([got[1]]), np.hypot([cx - x], [cy - y]), "d")
                inside += 1
            agree += 1
    assert 0.3 < inside / agree < 0.7  # both sides of the edge were tried
