"""A discrete joint trajectory with its container poses, saved to .npz and exported to CSV."""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from .jsonutil import to_json_data
from .validation import positive, short_repr

#: the arrays of a trajectory file, besides ``info`` (JSON text)
ARRAYS = ("t", "q", "u", "x", "R")


def _float_array(value: object, name: str) -> np.ndarray:
    """``value`` as a float array; ValueError naming ``Trajectory.<name>`` otherwise."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as err:
        raise ValueError(f"Trajectory.{name} must be an array of numbers: {err}") from None
    if arr.dtype.kind not in "iuf":
        raise ValueError(
            f"Trajectory.{name} must be an array of numbers, got dtype {arr.dtype} "
            f"({short_repr(value)})"
        )
    return arr.astype(float)


@dataclass
class Trajectory:
    """Joint trajectory on the grid t_k = k dt.

    Attributes:
        t: (N+1,) times [s].
        q: (N+1, n) joint positions [rad].
        u: (N, n) joint velocities held over each interval [rad/s].
        x: (N+1, 3) container origin positions [m], world frame.
        R: (N+1, 3, 3) container rotations (columns: container axes in the world frame).
        info: solver information (status, timings, slack, options).
    """

    t: np.ndarray
    q: np.ndarray
    u: np.ndarray
    x: np.ndarray
    R: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        t = _float_array(self.t, "t")
        if t.ndim != 1:
            raise ValueError(f"Trajectory.t must have shape (n,), got {t.shape}")
        if len(t) < 2:
            raise ValueError(
                f"Trajectory.t must hold at least 2 samples (t_0 and t_1 define dt), got {len(t)}"
            )
        if not np.all(np.isfinite(t)):
            raise ValueError(
                f"Trajectory.t must be finite, got non-finite values {t[~np.isfinite(t)]}"
            )
        steps = np.diff(t)
        if np.any(steps <= 0):
            k = int(np.flatnonzero(steps <= 0)[0])
            raise ValueError(
                f"Trajectory.t must be strictly increasing, got t[{k}] = {float(t[k])!r} and "
                f"t[{k + 1}] = {float(t[k + 1])!r}"
            )
        self.t = t
        n = len(t)
        for name, shape in (
            ("q", (n, None)),
            ("u", (n - 1, None)),
            ("x", (n, 3)),
            ("R", (n, 3, 3)),
        ):
            arr = _float_array(getattr(self, name), name)
            if arr.ndim != len(shape) or any(
                s is not None and s != a for s, a in zip(shape, arr.shape, strict=False)
            ):
                raise ValueError(f"Trajectory.{name} must have shape {shape}, got {arr.shape}")
            setattr(self, name, arr)
        if self.u.shape[1] != self.q.shape[1]:
            raise ValueError(
                f"Trajectory.u must have as many columns as q ({self.q.shape[1]}), "
                f"got {self.u.shape[1]}"
            )
        if self.info is None:
            self.info = {}
        if not isinstance(self.info, dict):
            raise ValueError(f"Trajectory.info must be a dict, got {short_repr(self.info)}")

    @property
    def dt(self) -> float:
        """The first sample interval [s] (the grid's step)."""
        return float(self.t[1] - self.t[0])

    @property
    def axis(self) -> np.ndarray:
        """Container axes R e_z, (N+1, 3)."""
        return self.R[:, :, 2]

    @classmethod
    def from_joints(
        cls, robot: Any, t: np.ndarray, q: np.ndarray, info: dict[str, Any] | None = None
    ) -> Trajectory:
        """Build from joint positions, computing u by differences and poses by Pinocchio:
        ``robot`` an :class:`~ocp_slosh.Robot`, ``t`` (K,) finite, strictly increasing times
        [s] with K >= 2, ``q`` (K, nq) joint positions [rad]; ValueError naming the one that
        is not. u_k = (q_{k+1} - q_k) / (t_{k+1} - t_k) [rad/s]."""
        from .robot import Robot  # noqa: PLC0415 - the robot module imports Pinocchio

        if not isinstance(robot, Robot):
            raise ValueError(f"robot must be an ocp_slosh.Robot, got {type(robot).__name__}")
        t, q = np.asarray(t, dtype=float), np.asarray(q, dtype=float)
        if t.ndim != 1 or len(t) < 2 or q.shape != (len(t), robot.nq):
            raise ValueError(
                f"t must be (K,) times with K >= 2 and q (K, {robot.nq}) joint positions, got "
                f"t {t.shape} and q {q.shape}"
            )
        steps = np.diff(t)
        if not (np.all(np.isfinite(t)) and np.all(steps > 0)):
            k = int(np.argmax(~np.isfinite(steps) | (steps <= 0)))
            raise ValueError(
                "t must be finite, strictly increasing times [s]; got "
                f"t[{k}] = {float(t[k])!r} and t[{k + 1}] = {float(t[k + 1])!r}"
            )
        poses = [robot.fk(qk) for qk in q]
        x = np.array([p for p, _ in poses])
        R = np.array([r for _, r in poses])
        u = np.diff(q, axis=0) / steps[:, None]  # each step by its own length
        return cls(t, q, u, x, R, dict(info or {}))

    def check_finite(self, label: str = "trajectory") -> None:
        """ValueError naming the first non-finite joint position or velocity (``label``: the
        trajectory's role in the message, e.g. "plan")."""
        for name in ("q", "u"):
            values = getattr(self, name)
            bad = np.argwhere(~np.isfinite(values))
            if len(bad):
                k, j = (int(v) for v in bad[0])
                raise ValueError(
                    f"{label}.{name} must be finite, got {values[k, j]} at sample {k}, "
                    f"joint {j + 1} ({len(bad)} such entries)"
                )

    def check_matches(self, problem: Any) -> None:
        """ValueError naming the mismatch when this is not a trajectory of ``problem``: its
        joint count (q's width vs the robot's nq), its sample count (len(t) vs N + 1), its time
        grid (t_k vs k dt), its start (q[0] vs q0, beyond 1e-6 rad) or, when ``info`` records
        it (every solver's and simulate's trajectories do), its goal (beyond 1 um)."""
        from .problem import Problem

        if not isinstance(problem, Problem):
            raise ValueError(f"problem must be an ocp_slosh.Problem, got {type(problem).__name__}")
        label = f"problem {problem.name!r}"
        nq = problem.robot.nq
        if self.q.shape[1] != nq:
            raise ValueError(
                f"trajectory q has {self.q.shape[1]} columns, but the robot "
                f"{problem.robot.name!r} of {label} has nq = {nq} joints"
            )
        if len(self.t) != problem.N + 1:
            raise ValueError(
                f"trajectory has {len(self.t)} samples (len(t)), but {label} has "
                f"N+1 = {problem.N + 1} (t_f = {problem.t_f:g} s, dt = {problem.dt:g} s)"
            )
        grid = problem.dt * np.arange(problem.N + 1)
        off = float(np.max(np.abs(self.t - grid)))
        if off > 1e-6:
            raise ValueError(
                f"trajectory time grid (t_0 = {self.t[0]:g} s, step {self.dt:g} s) is not the "
                f"grid t_k = k dt of {label} (dt = {problem.dt:g} s): max |t_k - k dt| = "
                f"{off:.3g} s"
            )
        dq = np.abs(self.q[0] - problem.q0)
        if float(dq.max()) > 1e-6:
            i = int(np.argmax(dq))
            raise ValueError(
                f"trajectory of another problem: its start q[0] differs from the q0 of {label} "
                f"by {dq[i]:.3g} rad on joint {i + 1} (tolerance 1e-6 rad)"
            )
        goal = (self.info or {}).get("goal")
        if goal is not None:
            try:
                goal = np.asarray(goal, dtype=float).reshape(3)
            except (TypeError, ValueError):
                raise ValueError(
                    f"trajectory info['goal'] must be the goal's 3 coordinates [m], got {goal!r}"
                ) from None
            off = float(np.linalg.norm(goal - problem.xf))
            if not off <= 1e-6:
                raise ValueError(
                    f"trajectory of another problem: it was made for the goal "
                    f"{np.round(goal, 4).tolist()} m, {1e3 * off:.1f} mm from the goal of {label}"
                )

    def check_consistent(self, robot: Any, tol: float = 1e-6) -> None:
        """ValueError naming the first disagreement when the arrays are not one motion, as
        :meth:`from_joints` builds every trajectory: u_k = (q_{k+1} - q_k) / dt [rad/s], and
        x_k, R_k the container's pose at q_k by ``robot``'s forward kinematics [m]; within
        ``tol`` (in rad/s, m, and for R's entries). A trajectory whose x was edited apart from
        its q was judged by its x and called success (the closed loop's commands, which differ
        from u on a physics plant, live in ``info["command"]``)."""
        motion = Trajectory.from_joints(robot, self.t, self.q)  # what the arrays should be
        du = np.abs(self.u - motion.u)
        if du.size and float(du.max()) > tol:
            k, j = np.unravel_index(int(np.argmax(du)), du.shape)
            raise ValueError(
                f"trajectory arrays disagree: u[{k}] of joint {j + 1} is {du[k, j]:.3g} rad/s "
                f"from (q[{k + 1}] - q[{k}]) / dt (a trajectory's u is its joints' differences)"
            )
        dx = np.abs(self.x - motion.x).max(axis=1)
        dR = np.abs(self.R - motion.R).max(axis=(1, 2))
        bad = np.flatnonzero((dx > tol) | (dR > tol))
        if bad.size:
            k = int(bad[0])
            what = f"x[{k}] is {dx[k]:.3g} m" if dx[k] > tol else f"R[{k}] is {dR[k]:.3g}"
            raise ValueError(
                f"trajectory arrays disagree: {what} from the forward kinematics of q[{k}] "
                "(a trajectory's poses are its joints' forward kinematics)"
            )

    # ---------------------------------------------------------------- files
    def save(self, path: str | Path) -> Path:
        """Write a .npz (arrays and info as JSON); ``.npz`` is appended to other names."""
        path = writable_path(path)
        np.savez(
            path,
            t=self.t,
            q=self.q,
            u=self.u,
            x=self.x,
            R=self.R,
            info=np.array(json.dumps(to_json_data(self.info, keep_non_finite=True))),
        )
        return path if path.suffix == ".npz" else path.with_suffix(path.suffix + ".npz")

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        """Read a file written by :meth:`save`; ValueError for a missing, truncated or corrupt
        file, or one that lacks an array or the info."""
        path = Path(path)
        if path.is_dir():
            raise ValueError(f"{str(path)!r} is a folder; expected a trajectory .npz file")
        if not path.is_file():
            raise ValueError(f"trajectory file not found: {str(path)!r}")
        arrays, text = _read_npz(path)
        try:
            info = json.loads(text)
        except ValueError as err:
            raise ValueError(f"{str(path)!r}: info is not JSON text ({err})") from None
        if not isinstance(info, dict):
            raise ValueError(f"{str(path)!r}: info must be a JSON object, got {short_repr(info)}")
        try:
            return cls(*(arrays[k] for k in ARRAYS), info)
        except ValueError as err:
            raise ValueError(f"{str(path)!r}: {err}") from None

    def resample(self, rate: float) -> dict[str, np.ndarray]:
        """Joint positions, velocities and container poses at ``rate`` [Hz]: at t_0 + j / rate
        and, where that grid does not end on it, at the end t_N too (the arrival is always a
        sample).

        Joint positions are piecewise linear (exact for the held-velocity model); ``u`` at a
        sample is the mean joint velocity over the interval to the next sample [rad/s] (the
        held command where the interval lies within one control step, so integrating ``u``
        gives ``q`` at every rate; the last sample's is the last step's command); container
        positions linear, rotations interpolated element-wise and projected on the nearest
        rotation (det +1).
        """
        t0, t1 = float(self.t[0]), float(self.t[-1])
        rate = check_sample_rate(rate, t1 - t0)
        t = t0 + np.arange(0.0, t1 - t0 + 0.5 / rate, 1.0 / rate)
        t = t[t <= t1 + 1e-12]
        if t[-1] < t1 - 1e-9 * max(1.0, t1):  # 33.3 Hz over 2 s ended at 1.98 s, moving
            t = np.append(t, t1)
        # a time on a step's boundary belongs to the step it starts, also where k dt rounds
        # above it (0.15000000000000002 for k = 3, dt = 0.05 against 0.15)
        tol = 1e-9 * float(np.min(np.diff(self.t)))
        k = np.clip(np.searchsorted(self.t, t + tol, side="right") - 1, 0, len(self.t) - 2)
        s = np.clip((t - self.t[k]) / (self.t[k + 1] - self.t[k]), 0.0, 1.0)[:, None]
        q = self.q[k] + s * (self.q[k + 1] - self.q[k])
        # an interval within one step moves at its command; one across steps (below the
        # control rate, or off its multiples) at the mean: the command held at t was not the
        # motion to the next sample (at 50 Hz from 100 Hz, 6 mrad off per sample)
        end = np.clip(np.searchsorted(self.t, t[1:] - tol, side="right") - 1, 0, len(self.u) - 1)
        mean = np.diff(q, axis=0) / np.diff(t)[:, None]
        u = np.vstack([np.where((end == k[:-1])[:, None], self.u[k[:-1]], mean), self.u[-1:]])
        x = self.x[k] + s * (self.x[k + 1] - self.x[k])
        R = self.R[k] + s[:, :, None] * (self.R[k + 1] - self.R[k])
        u_, _, vt = np.linalg.svd(R)
        # the nearest rotations, det +1: between two rotations half a turn apart the blend
        # can have det < 0, whose nearest orthogonal matrix u vt is a reflection
        flip = np.ones((len(R), 3))
        flip[:, 2] = np.sign(np.linalg.det(u_ @ vt))
        R = (u_ * flip[:, None, :]) @ vt
        return {"t": t, "q": q, "u": u, "x": x, "R": R}

    def to_csv(self, path: str | Path, rate: float | None = None) -> Path:
        """CSV with t [s], q_i [rad], u_i [rad/s] (joint velocity over the interval starting
        at t; 0 at the last sample), the container origin x, y, z [m] in the world frame (z
        up) and the container's rotation relative to the world as a unit quaternion qw, qx,
        qy, qz (scalar first, qw >= 0); on the control grid, or at another ``rate`` [Hz] when
        one is given. The header names the columns; the units are these."""
        if rate is None:
            data = {
                "t": self.t,
                "q": self.q,
                "u": np.vstack([self.u, np.zeros_like(self.u[-1:])]),
                "x": self.x,
                "R": self.R,
            }
        else:
            data = self.resample(rate)
            data["u"] = data["u"].copy()
            data["u"][-1] = 0.0
        path = writable_path(path)
        n = self.q.shape[1]
        quat = np.array([quaternion_wxyz(r) for r in data["R"]])
        header = (
            ["t"]
            + [f"q{i + 1}" for i in range(n)]
            + [f"u{i + 1}" for i in range(n)]
            + ["x", "y", "z", "qw", "qx", "qy", "qz"]
        )
        table = np.column_stack([data["t"], data["q"], data["u"], data["x"], quat])
        np.savetxt(path, table, delimiter=",", header=",".join(header), comments="", fmt="%.15g")
        return path


def quaternion_wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix, with w >= 0, by Pinocchio (Eigen's
    exact conversion, also at 180-degree rotations)."""
    x, y, z, w = pin.Quaternion(np.asarray(R, dtype=float)).coeffs()
    q = np.array([w, x, y, z])
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


#: the most samples of a resampled export (about 1 GB of CSV): a robot controller reads at
#: most some kHz, and a rate of 1e9 Hz would fill the memory before the file was written
MAX_SAMPLES = 1e7


def check_sample_rate(rate: object, duration: float) -> float:
    """``rate`` [Hz] of a resampled export as a float, checked: positive, at least two
    samples over the ``duration`` [s] of the motion (one sample, t_0, would stand for it) and
    at most MAX_SAMPLES."""
    try:
        rate = positive(rate, "rate")
    except ValueError:
        raise ValueError(
            f"rate must be a positive number of Hz (or None for the control grid), "
            f"got {short_repr(rate)}"
        ) from None
    if rate * duration < 1.0 - 1e-9:
        raise ValueError(
            f"rate must give at least two samples over the {duration:g} s motion, i.e. be "
            f">= {1.0 / duration:g} Hz, got {rate:g} Hz"
        )
    if rate * duration > MAX_SAMPLES:
        raise ValueError(
            f"rate must give at most {MAX_SAMPLES:g} samples over the {duration:g} s motion, "
            f"i.e. be <= {MAX_SAMPLES / duration:g} Hz, got {rate:g} Hz"
        )
    return rate


def writable_path(path: str | Path) -> Path:
    """``path`` as a Path whose folder exists (ValueError naming the folder otherwise)."""
    path = Path(path)
    if path.is_dir():  # save() would write the sibling path + ".npz" without a word
        raise ValueError(f"cannot write {str(path)!r}: it is a folder; expected a file path")
    folder = path.parent
    if not folder.is_dir():
        what = "is not a folder" if folder.exists() else "does not exist"
        raise ValueError(f"cannot write {path.name!r}: the folder {str(folder)!r} {what}")
    return path


def _read_npz(path: Path) -> tuple[dict[str, np.ndarray], str]:
    """The arrays and the info text of a trajectory file; ValueError for any defect."""
    where = repr(str(path))
    try:
        with zipfile.ZipFile(path) as zf:
            bad = zf.testzip()  # reads every member and checks its CRC
        if bad is not None:
            raise ValueError(f"member {bad!r} is corrupt (CRC mismatch)")
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in (*ARRAYS, "info") if k not in data.files]
            if not missing:
                arrays = {k: data[k] for k in ARRAYS}
                info = data["info"]
    except Exception as err:  # any defect of the file: zip, npy header, data, CRC
        raise ValueError(
            f"{where} is not a readable trajectory file (truncated or corrupt: "
            f"{type(err).__name__}: {' '.join(str(err).split())})"
        ) from None
    if missing:
        raise ValueError(
            f"{where} is not a trajectory file: missing {', '.join(map(repr, missing))} "
            f"(expected the arrays {list(ARRAYS)} and the JSON text 'info', as written by "
            "Trajectory.save)"
        )
    if info.dtype.kind != "U" or info.ndim != 0:
        raise ValueError(f"{where}: info must be JSON text, got an array of dtype {info.dtype}")
    return arrays, str(info)
