"""How the reproduction runs its trials: the default profile, or the reference code's.

The paper leaves some behaviours to its authors' code (BubblyBingBong/EKF) that its
numbers depend on. :class:`Profile` names each of them, so each can be switched on
alone (to measure what it changes) or all together (:meth:`Profile.reference_code`,
``ftc-gym reproduce --reference-code``). The default profile keeps the paper's
equations and a physically sensible robot: heading errors wrapped, a camera that
reports only what it can see from the true pose.

Every behaviour of the reference code that we found, and what covers it:

=============================================  ========================================
reference code                                  covered by
=============================================  ========================================
heading error of the controller not wrapped     ``wrap_heading=False``
look-ahead target: every segment from the end   ``reference_search``
backwards, first crossed wins, no limit on the
target's jump per step; hold within 0.1 in
camera reading at every step, noise from the    ``camera_every_step`` (``Camera(report=
distance to the image seen (or to (0, 0)),      "always")``)
heading unwrapped
a reading fused when an image is in the FOV     ``predicted_gating`` (``FilterConfig(
of the *predicted* pose, R from there           camera_gating="predicted")``)
heading innovation not wrapped                  ``raw_heading_innovation``
A at the predicted heading                      ``jacobian_at_prediction``
P0 = 0                                          ``zero_initial_covariance``
period sweep: truth advances int(dt / 1 ms) ms  ``whole_ms_truth`` (Fig. 13 only)
per filter step; controller at the filter
period; int(15 / dt) filter steps
no camera reading fused: R = 1e25 (soft skip)   not an option: a hard skip gives the same
                                                numbers to 1e-12 (tested)
model mode: encoder R = 1e8; odometry mode:     not an option: our exact limits (no
velocity Q = 1e10 (soft limits)                 update; v = E^-1 z) agree per step to
                                                1.1e-7 / 1e-9 relative (tested)
trials run the full 15 s, the robot holding     both profiles (``full_episode``): the
the end pose (no stop at the goal)              paper's trials are 15 s long
no walls: a robot off the field drives on       ``no_walls``
heading gain in wheel-rim units                 both profiles (the controller's units,
                                                :class:`ftc_gym.agents.pure_pursuit.PurePursuitConfig`)
=============================================  ========================================
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from ftc_gym.agents.pure_pursuit import PurePursuitConfig
from ftc_gym.config import Camera, FilterConfig, Timing

__all__ = ["Profile", "reference_periods"]

#: The reference code's period sweep (Fig. 13): from 0.01 s, the increment (0.001 s)
#: multiplied by 1.7 each time, in the reference's own float arithmetic.
REFERENCE_SWEEP = (0.01, 0.001, 1.7)


def reference_periods(count: int = 12) -> list[float]:
    """Fig. 13's filter periods (s) as the reference code computes them (floats as they
    accumulate: 0.01, 0.011, 0.0127, 0.01559, 0.020503, ...)."""
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise ValueError(f"count must be an int >= 1, got {count!r}")
    p, inc, factor = REFERENCE_SWEEP
    out = []
    for _ in range(count):
        out.append(p)
        p += inc
        inc *= factor
    return out


@dataclass(frozen=True)
class Profile:
    """Which reference-code behaviours the reproduction's trials use (default: none).

    - ``wrap_heading``: the controller wraps its heading error to (-pi, pi].
    - ``reference_search``: the reference controller's look-ahead search (every segment
      from the end backwards, no limit on the target's jump per step).
    - ``camera_every_step``: the reference camera, a reading at every step.
    - ``predicted_gating``: the filter fuses the reading when an image is in view of its
      predicted pose (``FilterConfig.camera_gating="predicted"``).
    - ``raw_heading_innovation``: the heading innovation is not wrapped.
    - ``jacobian_at_prediction``: eq. 17's A at the predicted heading.
    - ``zero_initial_covariance``: P0 = 0 (default 1e-4 I).
    - ``whole_ms_truth``: in the period sweep, the truth advances ``int(dt / 1 ms)`` ms
      per filter step of ``dt`` and an episode has ``int(15 / dt)`` filter steps (the
      default profile rounds each period to whole milliseconds instead).
    - ``no_walls``: a robot that leaves the field drives on (the reference code has no
      walls); by default leaving the field ends the trial.
    - ``full_episode``: trials run the full 15 s (the robot holds the end pose after
      reaching it), as the paper's; False stops at the goal (the env's task).
    """

    wrap_heading: bool = True
    reference_search: bool = False
    camera_every_step: bool = False
    predicted_gating: bool = False
    raw_heading_innovation: bool = False
    jacobian_at_prediction: bool = False
    zero_initial_covariance: bool = False
    whole_ms_truth: bool = False
    no_walls: bool = False
    full_episode: bool = True

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, bool):
                raise ValueError(f"Profile.{f.name} must be a bool, got {v!r}")

    @classmethod
    def reference_code(cls) -> Profile:
        """Every behaviour of the reference implementation the numbers depend on."""
        return cls(
            wrap_heading=False,
            reference_search=True,
            camera_every_step=True,
            predicted_gating=True,
            raw_heading_innovation=True,
            jacobian_at_prediction=True,
            zero_initial_covariance=True,
            whole_ms_truth=True,
            no_walls=True,
        )

    @property
    def is_reference_code(self) -> bool:
        """True when every reference-code behaviour is on."""
        return self == Profile.reference_code()

    def switched(self) -> list[str]:
        """Names of the options that differ from the default profile."""
        d = Profile()
        return [
            f.name for f in dataclasses.fields(self) if getattr(self, f.name) != getattr(d, f.name)
        ]

    def controller(self) -> PurePursuitConfig:
        """The pure-pursuit configuration (the paper's gains, in the paper's units)."""
        return PurePursuitConfig(
            wrap_heading=self.wrap_heading, reference_search=self.reference_search
        )

    def filter_config(
        self, period: float | None = None, base: FilterConfig | None = None
    ) -> FilterConfig:
        """The filter's configuration: ``base`` (default: the paper's) with this profile's
        options; ``period`` (s): its prediction step if not the control period."""
        kw: dict[str, Any] = {}
        if self.predicted_gating:
            kw["camera_gating"] = "predicted"
        if self.raw_heading_innovation:
            kw["wrap_innovation"] = False
        if self.jacobian_at_prediction:
            kw["jacobian_at"] = "predicted"
        if self.zero_initial_covariance:
            kw["initial_variance"] = (0.0,) * 6
        if period is not None:
            kw["period"] = period
        return dataclasses.replace(base or FilterConfig(), **kw)

    def env_kwargs(self, timing: Timing | None = None) -> tuple[tuple[str, Any], ...]:
        """Keyword overrides of the env (hashable, for grouping trials into batches)."""
        kw: list[tuple[str, Any]] = []
        if self.camera_every_step:
            kw.append(("camera", Camera(report="always")))
        if self.full_episode:
            kw.append(("goal_ends_episode", False))
        if self.no_walls:
            kw.append(("off_field_ends_episode", False))
        if timing is not None:
            kw.append(("timing", timing))
        return tuple(kw)

    def period_setup(
        self, period: float, episode_time: float = 15.0, dt: float = 0.001
    ) -> tuple[Timing, float | None]:
        """The env's timing and the filter's own period for a filter period (s) of Fig. 13.

        Default: the period rounded to whole truth steps (filter = control period), the
        episode ``ceil(episode_time / period)`` control steps. ``whole_ms_truth``: as the
        reference code, ``int(period / dt)`` truth steps per filter step (truncated, in
        float arithmetic), the filter predicting over ``period``, ``int(episode_time /
        period)`` filter steps.
        """
        if self.whole_ms_truth:
            ticks = int(period / dt)
            steps = int(episode_time / period)
            flt: float | None = None if math.isclose(ticks * dt, period, rel_tol=1e-12) else period
        else:
            ticks = max(1, round(period / dt))
            steps = math.ceil(episode_time / (ticks * dt) - 1e-9)
            flt = None
        timing = Timing(
            dt=dt, control_period=round(ticks * dt, 12), episode_time=round(steps * ticks * dt, 12)
        )
        return timing, flt
