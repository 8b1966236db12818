"""Benchmark: CPU time per navigation-filter step (IMU propagation, each update), per control
sample of the Navigator and, with ``--runs``, per closed-loop run with and without the filter,
beside this machine's yardstick measured in the same run.

Each step figure is the CPU time (``time.process_time``, as the yardstick) of ``--calls`` calls
divided by their number, repeated ``--repeat`` times: min / median / max. With ``--runs N
--scenario TOML --plan PLAN.npz`` it also flies run 0 of the scenario with funnel-MPC on MuJoCo
N times in this process with ``navigation.mode = "truth"`` and N times with ``"ekf"``
(alternating, no log; the first of each mode is a warm-up and not counted) and prints the CPU
seconds per run of each mode and their difference, the filter's cost per run. The yardstick
(``/work/shared/tools/yardstick.py``, median of 5 of a fixed mixed workload, in seconds) runs
in a subprocess before the benchmark; every median is also quoted as a ratio to it.

    python tools/bench_navigation.py [--repeat 7] [--calls 2000] [--yardstick PATH]
        [--runs 5 --scenario scenarios/thesis_dispersed.toml --plan PLAN.npz [--set K=V ...]]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from guidance.attitude import euler_rates_matrix
from pdgsim.config.navigation import NavigationSettings
from pdgsim.navigation.mekf import MEKF, FilterState, ImuNoise
from pdgsim.navigation.navigator import Navigator
from pdgsim.navigation.rotations import quat_exp
from pdgsim.navigation.sensors import ImuSample, Measurement

YARDSTICK = Path("/work/shared/tools/yardstick.py")
GRAVITY = np.array([0.0, 0.0, -9.81])


def yardstick(path: Path) -> float:
    """The yardstick's printed median (its last line), s."""
    out = subprocess.run([sys.executable, str(path)], check=True, capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1])


def per_call(fn: Callable[[], None], calls: int, repeat: int,
             reset: Callable[[], None] | None = None) -> list[float]:
    """CPU seconds per call of ``fn`` over ``calls`` calls, ``repeat`` times."""
    out = []
    for _ in range(repeat):
        if reset is not None:
            reset()
        t0 = time.process_time()
        for _ in range(calls):
            fn()
        out.append((time.process_time() - t0) / calls)
    return out


def _filter(s: NavigationSettings) -> tuple[MEKF, FilterState]:
    state = FilterState(0.0, np.array([200.0, 0.0, 300.0]), np.array([-10.0, 0.0, -15.0]),
                        quat_exp(np.array([0.05, -0.03, 0.1])), np.zeros(3), np.zeros(3),
                        np.diag([9.0] * 3 + [0.09] * 3 + [3e-6] * 3 + [1e-5] * 3 + [2e-11] * 3
                                + [9e-8] * 3 + [1e-8] * 6 + [1e-8] * 3 + [1e-8] * 6),
                        np.zeros(3))
    noise = ImuNoise(s.accel_noise_density, s.gyro_noise_density, s.accel_bias_random_walk,
                     s.gyro_bias_random_walk)
    return MEKF(state, GRAVITY, noise), state


def _descent(t: float) -> tuple[np.ndarray, np.ndarray]:
    """The kinematic descent of tests/test_navigation.py."""
    acc = np.array([0.4, 0.1, 0.6])
    r = np.array([200.0, 0.0, 300.0]) + np.array([-10.0, 0.0, -15.0]) * t + 0.5 * acc * t * t
    v = np.array([-10.0, 0.0, -15.0]) + acc * t
    th = np.array([0.1 * np.sin(0.5 * t), 0.08 * np.sin(0.3 * t + 1.0), 0.2 * np.sin(0.2 * t)])
    thd = np.array([0.05 * np.cos(0.5 * t), 0.024 * np.cos(0.3 * t + 1.0),
                    0.04 * np.cos(0.2 * t)])
    w = np.linalg.solve(euler_rates_matrix(th), thd)
    return np.concatenate([[40000.0], r, v, th, w]), acc


def run_costs(scenario: str, plan_path: str, overrides: list[str],
              runs: int) -> dict[str, list[float]]:
    """CPU seconds of each of ``runs`` runs per navigation mode (module docstring), and the
    samples flown per mode."""
    from pdgsim.config.scenario import load_scenario
    from pdgsim.files.planfile import load_plan
    from pdgsim.flight.builder import run_scenario

    plan = load_plan(plan_path)
    modes = {m: load_scenario(scenario, [*overrides, f'navigation.mode="{m}"'])
             for m in ("truth", "ekf")}
    out: dict[str, list[float]] = {"truth": [], "ekf": [], "truth_samples": [],
                                   "ekf_samples": []}
    for i in range(runs + 1):
        for mode, sc in modes.items():
            c0 = time.process_time()
            res = run_scenario(sc, plan, "funnel-mpc", "mujoco", None)
            if i > 0:
                out[mode].append(time.process_time() - c0)
                out[f"{mode}_samples"].append(res.samples)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--yardstick", type=Path, default=YARDSTICK)
    ap.add_argument("--runs", type=int, default=0, help="closed-loop runs per navigation mode")
    ap.add_argument("--scenario", help="scenario of the closed-loop runs")
    ap.add_argument("--plan", help="plan file (with funnel) of the closed-loop runs")
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    metavar="KEY=VALUE", help="scenario override of the closed-loop runs")
    args = ap.parse_args()
    if args.runs and not (args.scenario and args.plan):
        ap.error("--runs needs --scenario and --plan")
    unit = yardstick(args.yardstick)
    print(f"yardstick: {unit:.4f} s (median of 5, {args.yardstick})")

    s = NavigationSettings(mode="ekf")
    f, start = _filter(s)
    sample = ImuSample(np.array([0.3, -0.2, 11.5]), np.array([0.01, -0.02, 0.005]))
    dt = 1.0 / s.imu_rate_hz
    alt = Measurement("altimeter", 0.0, np.array([301.0]), np.array([6.0]))
    vel = Measurement("velocimeter", 0.0, np.array([-10.0, 0.5, -15.0]), np.full(3, 0.1))
    fix = Measurement("fix", 0.0, np.array([201.0, 1.0, 299.0]), np.full(3, 3.0))

    def reset() -> None:
        f.state = start

    f4, w4 = np.tile(sample.specific_force, (4, 1)), np.tile(sample.angular_rate, (4, 1))
    rows = [("MEKF.propagate (one IMU sample)",
             per_call(lambda: f.propagate(sample, dt), args.calls, args.repeat, reset)),
            ("MEKF.propagate_many (4 IMU samples)",
             per_call(lambda: f.propagate_many(f4, w4, dt), args.calls, args.repeat, reset)),
            ("MEKF.update_altimeter",
             per_call(lambda: f.update_altimeter(alt), args.calls, args.repeat, reset)),
            ("MEKF.update_velocimeter",
             per_call(lambda: f.update_velocimeter(vel), args.calls, args.repeat, reset)),
            ("MEKF.update_position",
             per_call(lambda: f.update_position(fix), args.calls, args.repeat, reset))]

    # the Navigator per control sample at the defaults: 50 Hz control, 200 Hz IMU (4 ticks),
    # 20 Hz altimeter and velocimeter, 1 Hz fix with 0.5 s latency (a position clone meanwhile);
    # with the truth-side NEES the loop logs
    rate = 50.0
    truth = [_descent(k / rate) for k in range(int(20 * rate) + 1)]  # a 20 s descent
    per_sample = []
    for i in range(args.repeat):
        nav = Navigator(s, GRAVITY, rate, np.random.default_rng(i))
        t0 = time.process_time()
        for k, (x, acc) in enumerate(truth):
            nav.step(k / rate, x, acc)
            nav.nees(x)
        per_sample.append((time.process_time() - t0) / len(truth))
    rows.append(("Navigator.step + nees (one 50 Hz sample)", per_sample))

    print(f"{'':44s} {'min':>9s} {'median':>9s} {'max':>9s}   median/yardstick")
    for name, ts in rows:
        med = statistics.median(ts)
        print(f"{name:44s} {min(ts) * 1e6:7.1f}us {med * 1e6:7.1f}us {max(ts) * 1e6:7.1f}us"
              f"   {med / unit:.2e}")
    sim_s = (len(truth) - 1) / rate
    med = statistics.median(per_sample) * len(truth)
    print(f"20 s descent: {med:.3f} s CPU ({sim_s / med:.0f}x real time), "
          f"{med / unit:.3f} yardsticks")
    if args.runs:
        c = run_costs(args.scenario, args.plan, args.overrides, args.runs)
        over = [e - t for t, e in zip(c["truth"], c["ekf"])]
        print(f"funnel-mpc on mujoco, run 0 of {args.scenario}, {args.runs} runs per mode "
              f"(samples: truth {c['truth_samples'][0]}, ekf {c['ekf_samples'][0]}), CPU s per run:")
        print(f"{'':44s} {'min':>9s} {'median':>9s} {'max':>9s}   median/yardstick")
        for name, ts in (("truth state", c["truth"]), ("EKF navigation", c["ekf"]),
                         ("EKF - truth (paired runs)", over)):
            med = statistics.median(ts)
            print(f"{name:44s} {min(ts):8.3f}s {med:8.3f}s {max(ts):8.3f}s   {med / unit:.3f}")


if __name__ == "__main__":
    main()
