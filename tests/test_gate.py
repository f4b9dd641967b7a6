"""The camera's chi-square gate (``FilterConfig(gate=...)``) rejects an injected outlier fix
and keeps the rest, in the single env, the vector env and for every built-in estimator.

The outlier is injected into the simulator's packet after the env's step and before the
estimator reads it: in the single env through a wrapper between the raw env and the
:class:`LocalizationWrapper` (which then takes its two-call path, env step then
estimator step), in the vector env by running :meth:`Localization.advance`'s two calls
with the packet changed in between. A first test shows each harness equals the env it
stands for, bit for bit. The outlier is a camera fix 60 in off in x; the control runs
the same episodes with that one fix dropped instead (``camera_valid`` 0). A gate that
rejects the outlier leaves the estimate exactly where dropping the fix leaves it; the
controller drives on the truth, so every run sees the same robot path.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from _episodes import RECORDED, episode

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym.config import EnvConfig, FilterConfig
from ftc_gym.core import CoreFilterModel
from ftc_gym.estimation.wrapper import LocalizationWrapper

STEPS = 300  # the episode's length (control steps)
AT = 150  # the outlier: the first camera fix from this step on
SHIFT = 60.0  # in, added to the fix's x: a fix that no gate should fuse
GATE = 0.99
ESTIMATORS = ("ekf", "ukf", "pf")


def tamper(packets: np.ndarray, robot: int, change: str | None) -> bool:
    """Change robot ``robot``'s camera fix in ``packets`` if it has one: ``"shift"`` moves
    it SHIFT in along x, ``"drop"`` drops it (``camera_valid`` 0), None leaves it. Returns
    whether there was a fix."""
    if not packets["camera_valid"][robot]:
        return False
    if change == "shift":
        packets["camera"][robot, 0] += SHIFT
    elif change == "drop":
        packets["camera_valid"][robot] = 0
    return True


class CameraTamper(gym.Wrapper):
    """Changes the first camera fix from step ``at`` on (:func:`tamper`) after the raw env's
    step, before the estimator above reads the packet; ``hit`` is that step."""

    def __init__(self, env: gym.Env, change: str | None, at: int = AT) -> None:
        super().__init__(env)
        self.change, self.at = change, at
        self.count, self.hit = 0, None

    def reset(self, **kwargs: Any) -> Any:
        self.count, self.hit = 0, None
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> Any:
        out = self.env.step(action)
        if self.hit is None and self.count >= self.at:
            if tamper(self.env.unwrapped.sim.packets, 0, self.change):
                self.hit = self.count
        self.count += 1
        return out


def single(estimator: str, gate: float | None, change: str | None) -> dict[str, Any]:
    """An episode of the single env with the camera fix changed by :class:`CameraTamper`;
    ``hit`` is the step changed."""
    raw = gym.make("FTCMecanum-v0", observation="raw", max_episode_steps=STEPS)
    tampered = CameraTamper(raw, change)
    env = LocalizationWrapper(tampered, filter_config={"gate": gate}, estimator=estimator)
    out = episode(env)
    out["hit"] = tampered.hit
    return out


def assert_same(a: dict[str, Any], b: dict[str, Any], skip: tuple[str, ...] = ()) -> None:
    """The two runs' per-step records and summaries equal bit for bit (but ``skip``)."""
    for k in RECORDED:
        if k not in skip:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    for k, v in a["localization"].items():
        if k not in skip:
            np.testing.assert_array_equal(v, b["localization"][k], err_msg=k)


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_the_single_env_harness_is_the_env(estimator: str) -> None:
    made = gym.make(
        "FTCMecanum-v0", filter_config={"gate": GATE}, estimator=estimator, max_episode_steps=STEPS
    )
    assert_same(single(estimator, GATE, None), episode(made))


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_the_gate_rejects_an_injected_outlier_and_keeps_the_rest(estimator: str) -> None:
    shifted = single(estimator, GATE, "shift")
    dropped = single(estimator, GATE, "drop")
    hit = shifted["hit"]
    assert hit is not None and hit == dropped["hit"]
    # rejecting the outlier is not having it: the estimate is not pulled, at that step or
    # after, and every other fix is fused or gated as without the outlier
    assert_same(shifted, dropped, skip=("camera_gated", "gated_fixes"))
    gated = shifted["camera_gated"]
    assert gated[hit] and not dropped["camera_gated"][hit]
    assert np.flatnonzero(gated != dropped["camera_gated"]).tolist() == [hit]
    loc = shifted["localization"]
    assert loc["gated_fixes"] == dropped["localization"]["gated_fixes"] + 1
    assert loc["gated_fixes"] == gated.sum()
    # the rest kept: every fix not gated is fused, and the gate took few of them
    ungated = single(estimator, None, "shift")
    assert loc["camera_fixes"] + loc["gated_fixes"] == ungated["localization"]["camera_fixes"]
    assert loc["camera_fixes"] > 100
    assert loc["gated_fixes"] <= 0.03 * loc["camera_fixes"]


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_without_the_gate_the_outlier_pulls_the_estimate(estimator: str) -> None:
    shifted = single(estimator, None, "shift")
    dropped = single(estimator, None, "drop")
    hit = shifted["hit"]
    assert hit == dropped["hit"]
    pull = shifted["estimate"][hit, :2] - dropped["estimate"][hit, :2]
    assert pull[0] > 1.0  # in, towards the outlier
    assert abs(pull[1]) < 0.5 * pull[0]
    np.testing.assert_array_equal(shifted["estimate"][:hit], dropped["estimate"][:hit])
    for run in (shifted, dropped):
        assert not run["camera_gated"].any()
        assert run["localization"]["gated_fixes"] == 0
    fixes = shifted["localization"]["camera_fixes"]
    assert fixes == dropped["localization"]["camera_fixes"] + 1


ROBOTS = 4
VICTIM = 2  # the sub-env whose fix is changed


def vector(
    change: str | None, monkeypatch: pytest.MonkeyPatch | None, estimator: str = "ekf"
) -> dict[str, Any]:
    """An episode of the vector env (gate GATE, ``estimator``) with sub-env VICTIM's first
    camera fix
    from step AT on changed between the simulator's and the estimator's step, as
    :meth:`Localization.advance` steps a user's estimator (``monkeypatch`` None: the
    env's own one-call step); ``hit`` is the step changed."""
    env = gym.make_vec(
        "FTCMecanum-v0",
        num_envs=ROBOTS,
        vectorization_mode="vector_entry_point",
        filter_config={"gate": GATE},
        estimator=estimator,
        max_episode_steps=STEPS,
    )
    loc = env.unwrapped._loc
    state = {"count": 0, "hit": None}

    def advance(actions: Any, pending: Any = None, outputs: Any = None, convert: Any = None) -> int:
        count = loc.sim.batch.step_actions(actions, pending, outputs, convert)
        if state["hit"] is None and state["count"] >= AT:
            if tamper(loc.sim.packets, VICTIM, change):
                state["hit"] = state["count"]
        state["count"] += 1
        loc.step()
        if outputs is not None:
            outputs.fill(loc.sim.batch, loc.assessor)
        return count

    if monkeypatch is not None:
        monkeypatch.setattr(loc, "advance", advance)
    out = episode(env, seed=7)
    out["hit"] = state["hit"]
    return out


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_the_vector_env_gates_the_injected_outlier_of_its_sub_env(
    estimator: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    own = vector(None, None, estimator)
    with monkeypatch.context() as m:
        assert_same(vector(None, m, estimator), own)  # the harness is the env
    with monkeypatch.context() as m:
        shifted = vector("shift", m, estimator)
    with monkeypatch.context() as m:
        dropped = vector("drop", m, estimator)
    hit = shifted["hit"]
    assert hit is not None and hit == dropped["hit"]
    assert shifted["camera_gated"].shape == (STEPS, ROBOTS)
    assert_same(shifted, dropped, skip=("camera_gated", "gated_fixes"))
    diff = np.argwhere(shifted["camera_gated"] != dropped["camera_gated"]).tolist()
    assert diff == [[hit, VICTIM]]
    assert shifted["camera_gated"][hit, VICTIM]
    extra = np.zeros(ROBOTS, dtype=np.int64)
    extra[VICTIM] = 1
    gated = shifted["localization"]["gated_fixes"]
    np.testing.assert_array_equal(gated, dropped["localization"]["gated_fixes"] + extra)
    np.testing.assert_array_equal(gated, shifted["camera_gated"].sum(axis=0))
    # the other sub-envs ran as without any change
    for k in ("estimate", "camera_gated"):
        others = np.arange(ROBOTS) != VICTIM
        np.testing.assert_array_equal(shifted[k][:, others], own[k][:, others])


#: A gate that no fix of these runs fails (its threshold: chi-square(3) at 1 - 1e-12, 58.9)
LOOSE = 1.0 - 1e-12


def made(estimator: str, gate: Any, n: int | None = None) -> dict[str, Any]:
    """An episode of the env as made (``n``: the vector env of ``n`` robots), with
    ``filter_config={"gate": gate}``, or no ``filter_config`` for ``gate="absent"``."""
    kw: dict[str, Any] = {"estimator": estimator, "max_episode_steps": STEPS}
    if gate != "absent":
        kw["filter_config"] = {"gate": gate}
    if n is None:
        return episode(gym.make("FTCMecanum-v0", **kw))
    env = gym.make_vec("FTCMecanum-v0", num_envs=n, vectorization_mode="vector_entry_point", **kw)
    return episode(env, seed=7)


@pytest.mark.parametrize("n", [None, ROBOTS], ids=["single", "vector"])
@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_a_gate_of_none_changes_nothing(estimator: str, n: int | None) -> None:
    """``gate=None`` is the run without a gate, bit for bit, and so is a gate that rejects
    nothing: the gate's test leaves the filter as it was."""
    none = made(estimator, None, n)
    assert none["camera_fused"].sum() > 100
    assert not none["camera_gated"].any()
    assert np.all(none["localization"]["gated_fixes"] == 0)
    assert_same(made(estimator, "absent", n), none)
    assert_same(made(estimator, LOOSE, n), none)


def test_the_gate_thresholds_are_scipys_chi_square_quantiles() -> None:
    """The C filter's thresholds (``gate_threshold[k]`` for a fix of k rows) are the
    ``gate`` quantiles of chi-square with k degrees of freedom; no gate: off."""
    stats = pytest.importorskip("scipy.stats")

    def params(flt: FilterConfig) -> np.ndarray:
        return CoreFilterModel.from_config(EnvConfig(), flt, "model+odometry+camera").filter_params

    for gate in (0.5, GATE, 0.9999):
        fp = params(FilterConfig(gate=gate))
        assert fp["gate"] == 1
        np.testing.assert_allclose(
            fp["gate_threshold"][1:], stats.chi2.ppf(gate, [1, 2, 3]), rtol=1e-10
        )
    assert params(FilterConfig())["gate"] == 0
