"""The MPC's ``measurement_gain`` (issues 14 and 16): gain 1 (the measurement itself) against
0.1 (the default), on A and/or B at zeta 0.3, on the ideal plant and on MuJoCo, without and
with 1e-3 rad joint noise and one step of latency.

    python benchmarks/mpc_measurement_gain.py A,B   # ~8 min; one line per run

Output of the last run: benchmarks/results/mpc_measurement_gain.txt (quoted in the README).
"""

from __future__ import annotations

import warnings

import numpy as np

import ocp_slosh as osl

LOOPS = (
    {},
    {"noise": 1e-3, "latency": 1, "seed": 0},
    {"plant": "mujoco"},
    {"plant": "mujoco", "noise": 1e-3, "latency": 1, "seed": 0},
)


def line(name: str, gain: float, loop: dict, m: osl.Metrics, fallbacks: int) -> str:
    return (
        f"{name} gain {gain} {loop} obj {m.objective:.4f} {m.status} {m.worst_family} "
        f"{m.worst_violation:.3g} arr {m.arrival_error_mm:.2f} mm slosh "
        f"{m.max_slosh_deg:.2f}/{m.residual_slosh_deg:.2f} tau {np.max(m.peak_torque_ratio):.2f} "
        f"fb {fallbacks}"
    )


def main(names: list[str]) -> None:
    warnings.simplefilter("ignore")
    for name in names:
        problem = osl.problems.load(name)
        ctl = osl.solvers.MPC(problem, 0.3)  # built once, the gain switched between runs
        for gain in (1.0, 0.1):
            ctl.measurement_gain = gain
            for loop in LOOPS:
                traj = ctl.run(warn=False, **loop)
                m = osl.evaluate(traj, problem)
                print(line(name, gain, loop, m, traj.info.get("fallback_steps", 0)), flush=True)


if __name__ == "__main__":
    from common import comma_list, script_parser  # noqa: PLC0415 - the script's own folder

    parser = script_parser(__doc__)
    parser.add_argument("problems", nargs="?", type=comma_list(), default=["A", "B"])
    main(parser.parse_args().problems)
