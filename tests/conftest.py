"""Shared fixtures: robots and problems are built once per test session."""

from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import ocp_slosh as osl  # noqa: E402


@pytest.fixture(scope="session")
def iiwa() -> osl.Robot:
    return osl.Robot.iiwa7()


@pytest.fixture(scope="session")
def problem_a() -> osl.Problem:
    return osl.problems.load("A")


@pytest.fixture(scope="session")
def problem_b() -> osl.Problem:
    return osl.problems.load("B")


@pytest.fixture(scope="session")
def coarse_toml(tmp_path_factory):
    """Scenario A's start and motion on a 20 ms grid (100 steps): the offline NLP stays quick."""
    q0 = np.degrees(osl.problems.load("A").q0)
    path = tmp_path_factory.mktemp("problems") / "A20.toml"  # file stem = name: runs are A20_...
    path.write_text(
        'name = "A20"\ndescription = "Scenario A on a 20 ms grid"\n\n[robot]\nmodel = "iiwa7"\n\n'
        "[motion]\nq0_deg = [" + ", ".join(f"{v:.6f}" for v in q0) + "]\n"
        "displacement = [0.0, 0.5, 0.0]\nt_f = 2.0\ndt = 0.02\n"
    )
    return path


class RolloutCache:
    """Online rollouts shared by several tests (each is computed once)."""

    def __init__(self) -> None:
        self._cache: dict[tuple, osl.Trajectory] = {}

    def get(self, problem: osl.Problem, zeta: float, **options) -> osl.Trajectory:
        key = (problem.name, zeta, tuple(sorted(options.items())))
        if key not in self._cache:
            self._cache[key] = osl.run_receding(problem, zeta, **options)
        return self._cache[key]


@pytest.fixture(scope="session")
def rollouts() -> RolloutCache:
    return RolloutCache()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
