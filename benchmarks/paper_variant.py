"""The paper's QP as written against the library's default, on the shared contract.

Runs the receding QP on problems A and B at zeta = 0 / 0.1 / 0.3 / 0.5 in several variants
and writes a markdown table (benchmarks/results/paper_variant.md) of the status that the
contract gives each run, with the numbers behind it. Run: ``python benchmarks/paper_variant.py``.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import ocp_slosh as osl
from ocp_slosh.problems import load

VARIANTS = {
    "default": {},
    "paper (eq. 12-13 + final list)": {"variant": "paper"},
    "paper, eq. 12-13 only": {"variant": "paper", "acceleration_bounds": False},
    "paper + commanded-acceleration tilt": {"variant": "paper", "tilt_acceleration": "commanded"},
    "default, commanded-acceleration tilt": {"tilt_acceleration": "commanded"},
    "commanded-acceleration tilt, no smoothing": {
        "tilt_acceleration": "commanded",
        "acceleration_smoothing": 0.0,
    },
    "default, cone_fraction=1": {"cone_fraction": 1.0},
}
ZETAS = (0.0, 0.1, 0.3, 0.5)


def main(problems: tuple[str, ...] = ("A", "B")) -> str:
    lines = [
        "| problem | zeta | variant | status | objective | max tilt error [deg] | "
        "max slosh [deg] | residual slosh [deg] | arrival [mm] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name in problems:
        problem = load(name)
        for zeta in ZETAS:
            for label, options in VARIANTS.items():
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    traj = osl.run_receding(problem, zeta, **options)
                m = osl.evaluate(traj, problem)
                status = m.status
                if m.worst_family and m.status != "success":
                    unit = osl.contract.UNITS[m.worst_family]
                    status += f" ({m.worst_violation:.2g} {unit})"
                lines.append(
                    f"| {name} | {zeta:g} | {label} | {status} | {m.objective:.4f} | "
                    f"{m.max_tilt_error_deg:.2f} | {m.max_slosh_deg:.2f} | "
                    f"{m.residual_slosh_deg:.2f} | {m.arrival_error_mm:.2f} |"
                )
                print(lines[-1], flush=True)
    return "\n".join(lines)


if __name__ == "__main__":
    table = main(tuple(sys.argv[1:]) or ("A", "B"))
    out = Path(__file__).parent / "results" / "paper_variant.md"
    out.write_text(
        "# The paper's QP as written vs the default (contract statuses)\n\n" + table + "\n"
    )
    print(f"wrote {out}")
