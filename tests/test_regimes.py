"""Observation regimes, per-episode randomization and the evaluate flags that set any
condition (issue 15, items 1, 2 and 4's ``ftc-gym evaluate`` flags)."""

from __future__ import annotations

import numpy as np

from ftc_gym.config import EnvConfig
from ftc_gym.core import NOISE_FIELDS, CoreSimulator, noise_fields


# -- the C core: a robot's own noise model and camera ----------------------------------
def _run_core(sim: CoreSimulator, steps: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        sim.step(rng.uniform(-1, 1, (sim.n, 4)))
        for rows, fields in ((sim.robots, ("state", "wheels", "rng", "tick")),
                             (sim.packets, sim.packets.dtype.names),
                             (sim.tasks, sim.tasks.dtype.names)):  # fmt: skip
            out += [rows[f].copy() for f in fields]
    return out


def _started(config: EnvConfig, n: int, seed: int) -> CoreSimulator:
    sim = CoreSimulator(config, n)
    rng = np.random.default_rng(seed)
    for i in range(n):
        state = np.zeros(6)
        state[:3] = (10.0 * i, 5.0, 0.3 * i)
        sim.start_robot(i, state, 0.0, rng)
    return sim


def test_own_model_with_the_worlds_values_is_bit_identical() -> None:
    """A robot given the world's own noise model and camera (``own_model`` 1) steps
    exactly as one that reads the world's params (``own_model`` 0), bit for bit."""
    cfg = EnvConfig(noise_scale=2.0)
    a, b = _started(cfg, 4, 1), _started(cfg, 4, 1)
    for i in (1, 3):
        b.set_world(i, 2.0, cfg.camera.fov_deg)
    assert b.robots["own_model"].tolist() == [0, 1, 0, 1]
    for name in NOISE_FIELDS:  # packed the same way as the params
        assert np.array_equal(b.robots[name], np.full(4, a.model.params[name]))
    a.reset()
    b.reset()
    for x, y in zip(_run_core(a, 200, 2), _run_core(b, 200, 2), strict=True):
        assert x.tobytes() == y.tobytes()


def test_own_model_changes_only_that_robot() -> None:
    """A robot with its own (noisier, wider-eyed) world differs; the others do not."""
    cfg = EnvConfig()
    a, b = _started(cfg, 3, 4), _started(cfg, 3, 4)
    b.set_world(1, 16.0, 170.0)
    assert b.robots["half_fov"][1] == noise_fields(cfg, 16.0, 170.0)["half_fov"]
    assert b.worlds[1].tolist() == (16.0, 170.0)
    assert b.worlds[0].tolist() == (1.0, 70.0)
    a.reset()
    b.reset()
    ra, rb = _run_core(a, 50, 5), _run_core(b, 50, 5)
    k = -(4 + len(a.packets.dtype.names) + len(a.tasks.dtype.names))  # the last state
    sa, sb = ra[k], rb[k]
    assert np.array_equal(sa[[0, 2]], sb[[0, 2]])
    assert not np.array_equal(sa[1], sb[1])
    # start_robot returns the robot to the world's model
    b.start_robot(1, np.zeros(6), 0.0, np.random.default_rng(0))
    assert b.robots["own_model"][1] == 0 and b.worlds[1].tolist() == (1.0, 70.0)
