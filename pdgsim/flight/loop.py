"""The closed loop: a controller flies a plant at the scenario's sampling rate.

At every sample t_k = t_0 + k / ``sim.sample_rate_hz`` the loop reads the plant state, asks the
controller for a control, and holds it until the next sample (the plant takes as many internal
steps as it needs inside one :meth:`Plant.step` call). The plan's final time t_f and the stop time
are extra samples (the hold before each is shortened), so every plant is sampled exactly at t_f.
At t_f (the one announced by a re-planning controller) the loop calls the plant's
``final_time()`` if it has one: the MuJoCo plant's terminal engine cutoffs
(``plant.final_cutoff_height``, ``plant.final_cutoff_apex``), unless the controller
``flies_to_contact`` (a terminal descent, ``[descent]``). Every sample is logged through
:class:`pdgsim.flight.sample_log.SampleLog`.

Navigation (``navigation.mode = "ekf"``, a :class:`pdgsim.navigation.navigator.Navigator` given
to :func:`simulate`): at every sample the loop hands the navigator the plant state and the
plant's true acceleration (:meth:`Plant.acceleration`), logs its estimate on ``/pdg/estimate``
and gives the controller the estimate instead of the plant state. The plant state still drives
the plant, the stop checks (divergence) and ``/pdg/state``. Without a navigator the loop is what
it was, call for call.

:func:`simulate` is the loop; its parts are :func:`start_loop` (setup), :func:`stop_reason`
(the checks at the top of a sample), :func:`fly_sample` (one control update and plant step),
:func:`take_events` (controller and plant events) and :func:`finish` (the end event).

A run ends (``/pdg/events`` ``{"event": "end", "reason": ...}``) with one of the reasons

- ``"plan_end"``: the plan's final time t_f; on a plant with ground contact (it has a
  ``touchdown`` summary, i.e. MuJoCo) t_f + ``sim.settle_timeout_s``;
- ``"settled"``: the plant reported that the vehicle settled on the ground after touchdown;
- ``"divergence"``: a non-finite state, a non-positive mass, the vehicle farther than
  ``sim.divergence_distance_m`` from the target, or a plant "divergence" event;
- ``"abort"``: the controller emitted an ``abort`` event (e.g. ``mpc.fallback = "abort"``);
- ``"wall_time"``: the run took longer than ``sim.wall_time_limit_s`` on the wall clock;
- ``"interrupted"``: Ctrl-C (the log is closed properly, then the interrupt propagates).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from guidance.dynamics import NX
from pdgsim.controllers.base import Controller, ControlUpdate
from pdgsim.files.log import RunLogger, jsonable
from pdgsim.files.planfile import Plan
from pdgsim.config.scenario import Scenario
from pdgsim.flight.sample_log import SampleLog, log_static
from pdgsim.navigation.navigator import Navigator
from pdgsim.simulation.disturbance import DisturbanceSchedule
from pdgsim.simulation.plants.base import Plant


@dataclass(frozen=True)
class RunResult:
    """Outcome of one run.

    Attributes
    ----------
    reason : why the run ended (see the module docstring)
    t_end : simulation time at the end, s
    x_final : (13,) last state
    samples : number of controller updates
    wall_time_s : wall time of the loop (plant, controller and logging)
    events : every plant and controller event, as logged
    touchdown : the plant's touchdown summary, if it has one
    """

    reason: str
    t_end: float
    x_final: np.ndarray
    samples: int
    wall_time_s: float
    events: tuple[dict[str, Any], ...] = ()
    touchdown: Any = None


@dataclass
class WallClock:
    """Wall time since the loop started; paces the loop in real time when asked."""

    realtime: bool
    wall0: float = field(default_factory=time.perf_counter)

    def elapsed(self) -> float:
        """Wall time since start, s."""
        return time.perf_counter() - self.wall0

    def pace(self, sim_elapsed: float) -> None:
        """Sleep until the wall clock reaches ``sim_elapsed`` (real-time runs only)."""
        if self.realtime:
            delay = sim_elapsed - self.elapsed()
            if delay > 0.0:
                time.sleep(delay)


@dataclass
class LoopState:
    """Where the loop is: time, sample counters, the final and stop times, the end reason.

    Attributes
    ----------
    t0, period : first sample time and sampling period, s
    t_final : the final time flown (a re-planning controller may move it), s
    settle_s : time after t_final the run goes on (plant with ground), s
    t_stop, eps : stop time and the time tolerance of the grid, s
    t, k, k_grid : current time, samples flown, samples on the regular grid
    reason : end reason once known, else ""
    final_told : whether the plant was told that t_final was reached
    events : every event logged so far, as records
    logger : where events go, or None
    """

    t0: float
    period: float
    t_final: float
    settle_s: float
    logger: RunLogger | None = None
    t_stop: float = 0.0
    eps: float = 0.0
    t: float = 0.0
    k: int = 0
    k_grid: int = 0
    reason: str = ""
    final_told: bool = False
    events: list[dict[str, Any]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.t = self.t0
        self.set_final_time(self.t_final)

    def set_final_time(self, t_final: float) -> None:
        """Move the final time (and with it the stop time and the grid tolerance)."""
        self.t_final = t_final
        self.t_stop = t_final + self.settle_s
        self.eps = 1e-9 * max(1.0, abs(self.t_stop))

    def next_time(self) -> float:
        """The next sample time: the regular grid, cut short at the final and the stop time."""
        t_next = self.t0 + (self.k_grid + 1) * self.period
        on_grid = True
        for bound in (self.t_final, self.t_stop):  # the plan's end is a sample, so is the stop
            if self.t < bound - self.eps and t_next > bound - self.eps:
                on_grid = abs(t_next - bound) <= self.eps
                t_next = bound
                break
        if on_grid:
            self.k_grid += 1
        return t_next

    def event(self, time_s: float, name: str, data: dict[str, Any]) -> None:
        """Record an event and log it on ``/pdg/events``."""
        self.events.append({"t": float(time_s), "event": name, **jsonable(data)})
        if self.logger is not None:
            self.logger.event(time_s, name, data)


def diverged(x: np.ndarray, target: tuple[float, float, float], limit: float) -> str | None:
    """Why the state ``x`` counts as diverged (non-finite, no mass, too far), or None."""
    if not math.isfinite(float(x.sum())):  # NaN and inf propagate through the sum
        return "non-finite state"
    if x[0] <= 0.0:
        return "non-positive mass"
    dist = math.dist(x[1:4].tolist(), target)
    if dist > limit:
        return f"{dist:.0f} m from the target (sim.divergence_distance_m = {limit:g})"
    return None


def start_loop(scenario: Scenario, plan: Plan, plant: Plant, logger: RunLogger | None,
               x0: np.ndarray | None) -> LoopState:
    """Set up a run: reset the plant to ``x0`` at the plan's first time and log the static scene.

    Raises
    ------
    ValueError
        ``x0`` of the wrong shape.
    """
    sim = scenario.sim
    t0 = float(plan.t[0])
    x0 = scenario.initial_state() if x0 is None else np.asarray(x0, float)
    if x0.shape != (NX,):
        raise ValueError(f"x0 must have shape ({NX},), got {x0.shape}")
    settle = sim.settle_timeout_s if hasattr(plant, "touchdown") else 0.0
    loop = LoopState(t0=t0, period=1.0 / sim.sample_rate_hz, t_final=float(plan.t[-1]),
                     settle_s=settle, logger=logger)
    plant.reset(x0, t0)
    if logger is not None:
        log_static(logger, plan, t0)
    return loop


def stop_reason(loop: LoopState, x: np.ndarray, scenario: Scenario,
                clock: WallClock) -> str | None:
    """The checks at the top of a sample: the end reason when the run stops here, else None."""
    sim = scenario.sim
    target = tuple(float(v) for v in scenario.target.position)
    why = diverged(x, target, sim.divergence_distance_m)
    if why is not None:
        if loop.reason != "divergence":  # the plant may have said so already
            loop.event(loop.t, "divergence", {"reason": why, "source": "runner"})
        return "divergence"
    if loop.reason:
        return loop.reason
    if loop.t >= loop.t_stop - loop.eps:
        return "plan_end"
    if clock.elapsed() > sim.wall_time_limit_s:
        loop.event(loop.t, "wall_time", {"limit_s": sim.wall_time_limit_s})
        return "wall_time"
    return None


def fly_sample(loop: LoopState, controller: Controller, plant: Plant,
               x: np.ndarray) -> tuple[ControlUpdate, np.ndarray, float]:
    """One sample: tell the plant t_f when reached, update the controller, step the plant.

    Returns
    -------
    update : the controller's output;  u_applied : (6,) the control the plant applied
    t_next : the next sample time
    """
    t = loop.t
    if not loop.final_told and t >= loop.t_final - loop.eps:  # the MuJoCo plant's final cutoff
        loop.final_told = True
        if not getattr(controller, "flies_to_contact", False):  # a terminal descent: no cutoff
            getattr(plant, "final_time", lambda: None)()
    upd = controller.update(t, x)
    announced = getattr(controller, "final_time", None)
    if announced is not None and float(announced) != loop.t_final and announced > t:
        loop.set_final_time(float(announced))  # a re-planning controller moved the landing time
    t_next = loop.next_time()
    plant.step(upd.u, t_next - t)
    applied = getattr(plant, "applied_control", None)
    u_applied = np.asarray(applied(), float) if applied is not None else np.asarray(upd.u)
    return upd, u_applied, t_next


def navigate(t: float, x: np.ndarray, plant: Plant, navigator: Navigator,
             samples: SampleLog) -> np.ndarray:
    """The navigator's estimate at sample t from the plant state ``x`` and acceleration, logged
    with its truth-side NEES (:meth:`Navigator.nees`): the state the controller flies on."""
    est = navigator.step(t, x, plant.acceleration())
    samples.estimate(t, est, navigator.nees(x) if samples.logger is not None else None)
    return est.x


def take_events(loop: LoopState, upd: ControlUpdate, controller: Controller,
                plant: Plant) -> None:
    """Log the controller's and the plant's events of this sample; an abort, a plant divergence
    or settling sets the end reason."""
    for ev in upd.events:  # a name, or (name, data) with fields for /pdg/events
        name, data = (ev, {}) if isinstance(ev, str) else ev
        loop.event(loop.t, name, {"source": controller.name, **data})
        if name == "abort":  # the controller gives up (e.g. mpc.fallback = "abort")
            loop.reason = "abort"
    for ev in plant.pop_events():
        loop.event(ev.t, ev.event, {"source": plant.name, **ev.data})
        if ev.event == "divergence":
            loop.reason = "divergence"
        elif ev.event == "settled" and not loop.reason:
            loop.reason = "settled"


def finish(loop: LoopState, plant: Plant, clock: WallClock) -> RunResult:
    """End a run: log the end event (reason, samples, wall time, final time flown)."""
    wall = clock.elapsed()
    x_final = plant.state()
    if loop.logger is not None:
        loop.logger.event(loop.t, "end", {"reason": loop.reason, "samples": loop.k,
                                          "wall_time_s": wall, "plan_t_final": loop.t_final})
    return RunResult(reason=loop.reason, t_end=loop.t, x_final=x_final, samples=loop.k,
                     wall_time_s=wall, events=tuple(loop.events),
                     touchdown=getattr(plant, "touchdown", None))


def simulate(
    scenario: Scenario, plan: Plan, controller: Controller, plant: Plant,
    logger: RunLogger | None = None, *, x0: np.ndarray | None = None,
    disturbance: DisturbanceSchedule | None = None, realtime: bool = False,
    navigator: Navigator | None = None,
) -> RunResult:
    """Fly ``controller`` on ``plant`` from ``x0`` over the plan's horizon (and settle time).

    Parameters
    ----------
    scenario : Scenario
        ``sim`` settings (sample rate, settle time, limits) and the target.
    plan : Plan
        Reference; its final time ends the run, unless the controller announces another one
        (an attribute ``final_time``: a re-planning controller with free final time).
    controller, plant
        Built with :func:`pdgsim.controllers.make_controller` /
        :func:`pdgsim.simulation.plants.make_plant` (or :func:`pdgsim.flight.builder.build_flight`).
    logger : RunLogger, optional
        Where to log; ``None`` logs nothing.
    x0 : ndarray (13,), optional
        Initial state; default ``scenario.initial_state()``.
    disturbance : DisturbanceSchedule, optional
        The schedule the plant was built with, logged on ``/pdg/disturbance``.
    realtime : bool
        Pace the loop to the wall clock (simulation time = wall time since start).
    navigator : Navigator, optional
        Fly the controller on its estimate (module docstring); ``None`` flies it on the plant
        state.

    Returns
    -------
    RunResult
    """
    loop = start_loop(scenario, plan, plant, logger, x0)
    samples = SampleLog.of_run(logger, scenario, plan, controller, disturbance)
    clock = WallClock(realtime)
    try:
        while True:
            x = plant.state()
            if logger is not None:
                logger.state(loop.t, x)
            reason = stop_reason(loop, x, scenario, clock)
            if reason is not None:
                loop.reason = reason
                break
            x_ctrl = x if navigator is None else navigate(loop.t, x, plant, navigator, samples)
            upd, u_applied, t_next = fly_sample(loop, controller, plant, x_ctrl)
            samples.write(loop.k, loop.t, upd, u_applied)
            take_events(loop, upd, controller, plant)
            loop.k += 1
            loop.t = t_next
            if logger is not None:
                logger.maybe_flush()
            clock.pace(loop.t - loop.t0)
    except KeyboardInterrupt:
        if logger is not None:
            logger.event(loop.t, "end", {"reason": "interrupted", "wall_time_s": clock.elapsed()})
            logger.close()
        raise
    return finish(loop, plant, clock)


__all__ = ["LoopState", "RunResult", "WallClock", "diverged", "finish", "fly_sample",
           "navigate", "simulate", "start_loop", "stop_reason", "take_events"]
