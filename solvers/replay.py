"""Replaying a planned trajectory as a controller, for a closed loop on any plant.

``PlanReplay(problem, plan)`` commands the plan's joint velocity with a proportional
correction towards its joint positions: u_k = u_plan,k + gain (q_plan,k - q_measured), clipped to
the joint box every controller keeps (:meth:`~ocp_slosh.robot.Robot.safe_command`: inside the
velocity limits, towards the position box). Units: rad, rad/s, 1/s.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ocp_slosh.discretization import grid_step
from ocp_slosh.problem import Problem
from ocp_slosh.trajectory import Trajectory
from ocp_slosh.validation import positive


class PlanReplay:
    """A planned trajectory (e.g. from ``plan_offline``) as a feedback controller.

    Args:
        problem: the problem the plan solves (its grid).
        plan: the planned trajectory (N+1 samples on the problem's grid).
        gain: proportional gain on the joint position error [1/s] (0: pure feed-forward;
            below 2 / dt, beyond which the ideal plant's loop diverges, latency aside).
            Default 5, by measurement (benchmarks/tracking.py): on MuJoCo, whose drive ramps
            each command over its step and so runs half a step behind the plan, gain 10
            pushed against that lag and moved B's slosh 0.5 deg (11 %) off the plan; gain 0
            drifts with any disturbance; 5 keeps A and B within 5 % and 1 mm.
    """

    def __init__(self, problem: Problem, plan: Trajectory, gain: float = 5.0) -> None:
        if not isinstance(plan, Trajectory):
            raise ValueError(f"plan must be an ocp_slosh.Trajectory, got {type(plan).__name__}")
        plan.check_matches(problem)
        plan.check_finite("plan")
        self.problem, self.plan = problem, plan
        self.gain = positive(gain, "gain", allow_zero=True)
        if self.gain * problem.dt >= 2.0:  # the error's factor per step, 1 - gain dt, <= -1
            raise ValueError(
                f"gain must be below 2 / dt = {2.0 / problem.dt:g} 1/s on a grid of "
                f"{problem.dt:g} s, got {self.gain:g}: each step's correction overshoots the "
                "error and the loop diverges (the default 5)"
            )
        self.last: dict[str, Any] = {}

    def reset(self) -> None:
        self.last = {}

    def step(self, q: np.ndarray, t: float) -> np.ndarray:
        """Joint velocity command [rad/s] at time ``t`` for the measured ``q`` [rad]: finite and
        within the velocity limits; a non-finite entry of ``q`` (a dropped sample) is replaced
        by the plan's position, a fallback step (``self.last["fallback"]``)."""
        tic = time.perf_counter()
        robot = self.problem.robot
        k = grid_step(t, self.problem.dt)
        q, dropped = robot.measured_q(q, self.plan.q[min(k, self.problem.N)])
        if k >= self.problem.N:  # after t_f: at rest, whatever was measured
            self.last = {"k": k, "status": "done", "success": True, "fallback": False,
                         "slack": 0.0, "solve_time": time.perf_counter() - tic}  # fmt: skip
            return np.zeros_like(q)
        u = self.plan.u[k] + self.gain * (self.plan.q[k] - q)
        u = robot.safe_command(q, u, self.problem.dt)
        status = robot.dropout_status(dropped, "the plan's", "success") if dropped else "success"
        status = robot.outside_limits_status(q, status)
        self.last = {"k": k, "status": status, "success": not dropped, "fallback": bool(dropped),
                     "slack": 0.0, "solve_time": time.perf_counter() - tic}  # fmt: skip
        return u

    def describe(self) -> dict[str, Any]:
        """The options recorded in ``traj.info``, with the plan's own."""
        keep = ("zeta", "tilt", "free_yaw", "acceleration_bounds", "method", "slosh_model")
        return {
            **{k: self.plan.info[k] for k in keep if k in self.plan.info},
            "method": "plan_replay",
            "plan_method": self.plan.info.get("method"),
            "gain": self.gain,
        }

    def run(self, **closed_loop: Any) -> Trajectory:
        """The closed loop through :func:`ocp_slosh.simulate.simulate`."""
        from ocp_slosh.simulate import simulate  # noqa: PLC0415 - core service

        return simulate(self.problem, self, **closed_loop)
