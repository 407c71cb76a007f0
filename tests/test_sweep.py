"""Sweeps (issue 17): the task generator, the store, the process pool against a Dask
LocalCluster, the kill test, bad input and the CLI."""

from __future__ import annotations

import contextlib
import dataclasses
import os
import signal
import sqlite3
import subprocess
import sys
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import ocp_slosh as osl
from ocp_slosh.cli import main
from ocp_slosh.metrics import Metrics
from ocp_slosh.problems import task_generator, tasks
from ocp_slosh.problems.tasks import Task

pd = pytest.importorskip("pandas")
distributed = pytest.importorskip("distributed")
from ocp_slosh import sweep  # noqa: E402 - after the extra's check
from ocp_slosh.sweep.report import share_text, write_report  # noqa: E402

#: short tasks (6-8 control steps of 50 ms) keep the 80-record sweeps lean
SHORT = {"length": (0.03, 0.06), "duration": (0.3, 0.4), "dt": 0.05}
ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def short_tasks() -> list[Task]:
    return task_generator.generate(20, seed=11, **SHORT)


@pytest.fixture(scope="module")
def pool_and_dask(short_tasks, tmp_path_factory) -> tuple[Path, Path]:
    """20 tasks x greedy, offline x zeta 0.1, 0.3 through the process pool and through a
    two-worker Dask LocalCluster, each into its own store."""
    folder = tmp_path_factory.mktemp("sweep")
    pool_store, dask_store = folder / "pool.sqlite", folder / "dask.sqlite"
    args = (short_tasks, ["greedy", "offline"], [0.1, 0.3])
    s1 = sweep.run(*args, pool_store, workers=2, progress=False)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster, distributed.Client(cluster) as client:  # fmt: skip
        s2 = sweep.run(*args, dask_store, executor=client, progress=False)
    assert s1.stored == s2.stored == 80 and s1.errors == s2.errors == 0
    return pool_store, dask_store


def _comparable(frame: pd.DataFrame) -> list[dict]:
    """The records without the fields that measure the run (time, host), NaN as None so that
    two records compare equal exactly when every value is the same float, text or list."""
    keep = frame.drop(columns=list(sweep.VOLATILE)).astype(object)
    return keep.where(keep.notna(), None).to_dict("records")


# ---------------------------------------------------------------------------- acceptance
def test_pool_and_dask_give_identical_records(pool_and_dask, short_tasks) -> None:
    pool, dask = (sweep.read(p) for p in pool_and_dask)
    assert len(pool) == len(dask) == 80
    keys = {(t.id, m, z) for t in short_tasks for m in ("greedy", "offline") for z in (0.1, 0.3)}
    assert set(zip(pool.task, pool.method, pool.zeta, strict=True)) == keys
    dicts = {"violations", "compute", "judged_with"}  # flattened into their own columns
    metric_names = {f.name for f in dataclasses.fields(Metrics)} - dicts
    assert metric_names <= set(pool.columns)
    assert (pool.judged_zeta == pool.zeta).all()  # each record judged on its own corridor
    assert _comparable(pool) == _comparable(dask)
    nudged = pool.assign(objective=pool.objective + 1e-15 * (pool.index == 7))
    assert _comparable(nudged) != _comparable(pool)  # the comparison sees round-off
    hosts = {h.split(":")[1] for h in dask.host}  # pid of the worker process
    assert len(hosts) == 2 and os.getpid() not in {int(h) for h in hosts}


def test_records_match_a_direct_solve(pool_and_dask, short_tasks) -> None:
    """The stored record is the public API's result: run_receding / plan_offline + evaluate."""
    frame = sweep.read(pool_and_dask[0]).set_index(["task", "method", "zeta"])
    task = short_tasks[3]
    problem = task.problem()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        greedy = osl.run_receding(problem, 0.3)
        offline = osl.plan_offline(problem, 0.3, on_failure="return")
    for method, traj in (("greedy", greedy), ("offline", offline)):
        m = osl.evaluate(traj, problem)
        row = frame.loc[(task.id, method, 0.3)]
        assert row.status == m.status
        assert row.objective == m.objective
        assert row.max_slosh_deg == m.max_slosh_deg
        assert row.violation_tilt == m.violations["tilt"]


def _alive_in_group(pgid: int) -> list[str]:
    """Command lines of the processes of group ``pgid`` that are not zombies (/proc: Linux).
    The driver's resource tracker exits when the driver does, and may be a zombie a moment
    until PID 1 reaps it."""
    alive = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError):
            fields = stat.read_text().rsplit(")", 1)[1].split()
            if int(fields[2]) == pgid and fields[0] != "Z":  # fields: state, ppid, pgrp, ...
                alive.append((stat.parent / "cmdline").read_text().replace("\0", " "))
    return alive


def test_ctrl_c_stops_a_pool_sweep_at_once(tmp_path) -> None:
    """Ctrl-C reaches the driver and its two pool workers (the terminal's process group): the
    driver waited for the workers' solves at shutdown and hung (over 10 minutes), or a worker
    printed its KeyboardInterrupt traceback. Now: one line, exit 130, no process left, and
    the records stored before it intact."""
    task_list = task_generator.generate(6, seed=5, length=(0.1, 0.2), duration=(1.0, 1.2))
    task_file = tasks.save_csv(task_list, tmp_path / "tasks.csv")
    store = tmp_path / "int.sqlite"
    cmd = [sys.executable, "-m", "ocp_slosh.cli", "sweep", "--task-file", str(task_file),
           "--methods", "greedy,offline", "--zetas", "0.1,0.3", "--store", str(store),
           "--workers", "2", "--no-progress"]  # fmt: skip
    # SIGINT at its default in the child: a shell's background job (``nohup pytest &``)
    # ignores it, Python then installs no KeyboardInterrupt handler and the sweep ran on
    proc = subprocess.Popen(
        cmd,
        start_new_session=True,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # noqa: PLW1509
    )
    try:
        count, deadline = 0, time.monotonic() + 120
        while count < 2 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
            if store.is_file():
                with (
                    sqlite3.connect(store, timeout=60) as db,
                    contextlib.suppress(sqlite3.OperationalError),
                ):
                    count = db.execute("SELECT count(*) FROM records").fetchone()[0]
        os.killpg(proc.pid, signal.SIGINT)  # as the terminal sends it
        _, err = proc.communicate(timeout=120)  # a hang fails here
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert proc.returncode == 130, err
    assert err.strip().splitlines() == ["ocp-slosh sweep: interrupted"], err
    deadline = time.monotonic() + 10  # the tracker's exit follows the driver's
    while _alive_in_group(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _alive_in_group(proc.pid) == []  # no worker outlived the driver (were orphaned)
    with sqlite3.connect(store) as db:
        assert db.execute("PRAGMA integrity_check").fetchone() == ("ok",)
        assert 2 <= db.execute("SELECT count(*) FROM records").fetchone()[0] < 24


def test_an_interrupted_pool_stops_its_workers_without_waiting() -> None:
    """The pool's workers ignore SIGINT (the driver handles it), and an interrupt in the
    driver terminates a worker mid-task instead of waiting for it (the pool's own shutdown
    waited: a 30 s task finished first)."""
    from ocp_slosh.sweep.executors import open_executor  # noqa: PLC0415

    with open_executor(None, 1) as (pool, _):
        assert pool.submit(signal.getsignal, signal.SIGINT).result() == signal.SIG_IGN
    with pytest.raises(KeyboardInterrupt), open_executor(None, 1) as (pool, _):
        sleeping = pool.submit(time.sleep, 30.0)
        while not sleeping.running():
            time.sleep(0.01)
        workers = list(pool._processes.values())  # (started on the first submission)
        raise KeyboardInterrupt
    assert not sleeping.done() or sleeping.exception() is not None  # never slept its 30 s
    assert workers and not any(w.is_alive() for w in workers)


def test_kill_and_resume(tmp_path) -> None:
    """SIGKILL a sweep mid-way: every finished record survives unchanged, none is corrupt, and
    the rerun completes every (task, method, zeta) exactly once."""
    task_list = task_generator.generate(8, seed=5, length=(0.1, 0.2), duration=(1.0, 1.2))
    task_file = tasks.save_csv(task_list, tmp_path / "tasks.csv")
    store = tmp_path / "kill.sqlite"
    zetas = "0.1,0.2,0.3"
    cmd = [sys.executable, "-m", "ocp_slosh.cli", "sweep", "--task-file", str(task_file),
           "--methods", "greedy", "--zetas", zetas, "--store", str(store), "--workers", "1",
           "--no-progress"]  # fmt: skip
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL)
    try:
        count, deadline = 0, time.monotonic() + 120
        while count < 4 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
            if store.is_file():  # (the file exists a moment before its tables do)
                with (
                    sqlite3.connect(store, timeout=60) as db,
                    contextlib.suppress(sqlite3.OperationalError),
                ):
                    count = db.execute("SELECT count(*) FROM records").fetchone()[0]
    finally:
        with contextlib.suppress(ProcessLookupError):  # (gone already: the assert below says so)
            os.killpg(proc.pid, signal.SIGKILL)  # the driver and its pool worker
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    with sqlite3.connect(store) as db:
        assert db.execute("PRAGMA integrity_check").fetchone() == ("ok",)
        before = db.execute("SELECT * FROM records ORDER BY task, zeta").fetchall()
    assert 4 <= len(before) < 24, "the kill must land mid-way"
    summary = sweep.run(task_list, ["greedy"], [0.1, 0.2, 0.3], store, workers=1, progress=False)
    assert summary.skipped == len(before) and summary.stored == 24 - len(before)
    with sqlite3.connect(store) as db:
        after = db.execute("SELECT * FROM records ORDER BY task, zeta").fetchall()
        keys = db.execute("SELECT task, method, zeta, count(*) FROM records GROUP BY 1, 2, 3")
        counts = {(t, m, z): n for t, m, z, n in keys}
    expected = {(t.id, "greedy", z) for t in task_list for z in (0.1, 0.2, 0.3)}
    assert set(counts) == expected and set(counts.values()) == {1}
    assert set(before) <= set(after)  # the records finished before the kill, unchanged


# ---------------------------------------------------------------------------- generator
def test_generator_is_seeded_and_prefix_stable() -> None:
    a = task_generator.generate(5, seed=3)
    b = task_generator.generate(5, seed=3)
    c = task_generator.generate(5, seed=4)
    assert [t.as_dict() for t in a] == [t.as_dict() for t in b]
    assert [t.id for t in task_generator.generate(2, seed=3)] == [t.id for t in a[:2]]
    assert len({t.id for t in a + c}) == 10  # distinct tasks, distinct ids


def test_task_ids_are_stable() -> None:
    task = Task(q0=(0.1, 0.5, 0.0, -1.2, 0.0, 1.0, 0.0), displacement=(0.0, 0.3, 0.0))
    assert task.id == "14919ee8e441"  # pinned: an id must not change between versions
    shuffled = dict(reversed(list(task.as_dict().items())))
    assert Task.from_dict(shuffled).id == task.id
    assert Task(q0=np.array(task.q0) + 1e-11, displacement=task.displacement).id == task.id
    assert Task(q0=task.q0, displacement=(0.0, 0.3, 1e-5)).id != task.id
    listed = task_generator.generate(4, seed=8)
    ids = [t.id for t in listed]
    assert [t.id for t in reversed(listed)] == ids[::-1]


def test_generated_tasks_are_upright_inside_limits_and_reachable(iiwa) -> None:
    """Checked with Pinocchio's numerical kinematics directly."""
    model = iiwa.model
    data, fid = model.createData(), model.getFrameId("glass")
    margin = task_generator.DEFAULT_MARGIN

    def pose(q):
        pin.framesForwardKinematics(model, data, np.asarray(q))
        return data.oMf[fid].translation.copy(), data.oMf[fid].rotation.copy()

    for task in task_generator.generate(8, seed=21):
        q0 = np.array(task.q0)
        assert np.all(q0 >= model.lowerPositionLimit + margin - 1e-9)
        assert np.all(q0 <= model.upperPositionLimit - margin + 1e-9)
        x0, R0 = pose(q0)
        assert np.degrees(np.arccos(min(1.0, R0[2, 2]))) < 0.01
        assert 0.2 - 1e-9 <= task.length <= 0.5 + 1e-9
        elevation = np.degrees(np.arcsin(task.displacement[2] / task.length))
        assert abs(elevation) <= 20.0 + 1e-6
        steps = task.t_f / task.dt
        assert abs(steps - round(steps)) < 1e-9 and 1.5 - 0.005 <= task.t_f <= 3.0 + 0.005
        path = task_generator.reach(task)
        x_goal, R_goal = pose(path[-1])
        assert np.linalg.norm(x_goal - (x0 + np.array(task.displacement))) < 1e-6
        assert np.degrees(np.arccos(min(1.0, R_goal[2, 2]))) < 1e-3
        assert np.all(np.abs(path - np.clip(path, model.lowerPositionLimit + margin,
                                            model.upperPositionLimit - margin)) < 1e-9)  # fmt: skip
        assert task.problem().start_tilt_deg < 0.01


def test_unreachable_task_is_rejected() -> None:
    far = Task(q0=osl.problems.load("A").q0, displacement=(0.0, 0.0, 2.0))  # 2 m up
    assert task_generator.reach(far) is None
    with pytest.raises(ValueError, match="not reachable"):
        task_generator.check_reachable([far])


def test_task_files_round_trip(tmp_path, short_tasks) -> None:
    back = tasks.load(tasks.save_csv(short_tasks[:3], tmp_path / "t.csv"))
    assert [t.id for t in back] == [t.id for t in short_tasks[:3]]
    a = osl.problems.load("A")
    toml = tmp_path / "t.toml"
    toml.write_text(
        f"[[task]]\nq0_deg = {np.degrees(a.q0).tolist()}\ndisplacement = [0.0, 0.5, 0.0]\n"
        "[[task]]\nq0 = [0.1, 0.5, 0.0, -1.2, 0.0, 1.0, 0.0]\ndisplacement = [0, 0.3, 0]\n"
    )
    listed = tasks.load(toml)
    assert listed[1].id == "14919ee8e441"
    assert np.allclose(listed[0].problem().x0, a.x0, atol=1e-8)


# ---------------------------------------------------------------------------- store
def test_store_never_writes_a_record_twice(tmp_path) -> None:
    record = {"task": "abc", "method": "greedy", "zeta": 0.1, "status": "success",
              "objective": 0.5, "message": None, "metrics": {"x": 1.0}, "options": {},
              "versions": {}, "compute_time_s": 1.0, "host": "h:1", "finished_at": "t"}  # fmt: skip
    with sweep.Store(tmp_path / "s.sqlite") as a, sweep.Store(tmp_path / "s.sqlite") as b:
        assert a.put(record)
        assert not b.put({**record, "objective": 0.9, "zeta": 0.1 + 1e-13})  # same key
    rows = pd.read_sql("SELECT * FROM records", sqlite3.connect(tmp_path / "s.sqlite"))
    assert len(rows) == 1 and rows.objective[0] == 0.5


def test_exception_in_a_task_is_a_record(tmp_path, short_tasks, monkeypatch) -> None:
    """Any concurrent.futures executor works; a task that raises is stored as an error."""
    from ocp_slosh.sweep import methods  # noqa: PLC0415

    def failing(method):
        def solve(problem, zeta, **options):
            raise ValueError("the solver of this test fails on no-such-qp")

        return solve

    store = tmp_path / "e.sqlite"
    with ThreadPoolExecutor(1) as pool, monkeypatch.context() as patch:
        patch.setattr(methods, "solver_of", failing)  # in this process: the pool's threads
        summary = sweep.run(
            short_tasks[:2], ["greedy"], [0.1], store, executor=pool, progress=False
        )
    frame = sweep.read(store)
    assert summary.errors == summary.failed == 2 and len(frame) == 2
    assert all(s.startswith("error: ValueError: ") and "no-such-qp" in s for s in frame.status)
    assert frame.objective.isna().all() and "max_slosh_deg" in frame.columns
    # a store of errors only is reported, not a crash (matplotlib's boxplot of no groups)
    files = {p.name for p in write_report(store, tmp_path / "report")}
    assert files == {"report.md", "failures.png"}
    text = (tmp_path / "report" / "report.md").read_text()
    assert "| greedy | 0.1 | 2 | 0 % | 2 | error: ValueError: " in text
    # error records hold no result: a rerun (here with the corrected options) solves them
    # again and replaces them, and a result is never replaced
    with ThreadPoolExecutor(1) as pool:
        again = sweep.run(short_tasks[:2], ["greedy"], [0.1], store, executor=pool,
                          progress=False)  # fmt: skip
    frame = sweep.read(store)
    assert again.stored == 2 and again.skipped == 0 and len(frame) == 2
    assert not any(s.startswith("error") for s in frame.status)
    with ThreadPoolExecutor(1) as pool:
        assert sweep.run(short_tasks[:2], ["greedy"], [0.1], store, executor=pool,
                         progress=False).skipped == 2  # fmt: skip
    with pytest.raises(ValueError, match="solved with options"):
        sweep.run(short_tasks[:2], ["greedy"], [0.1], store, workers=1, progress=False,
                  options={"greedy": {"solver": "osqp"}})  # fmt: skip


def test_results_of_other_code_are_named(tmp_path, short_tasks) -> None:
    """A store holding results that other ocp_slosh source made (e.g. judged by an older
    status rule, under the same version string): the rerun warns and counts them, and the
    report says its records come from more than one code state."""
    from ocp_slosh.sweep.methods import source_fingerprint

    store = tmp_path / "mixed.sqlite"
    old = {"task": short_tasks[1].id, "method": "greedy", "zeta": 0.1, "status": "success",
           "objective": 0.5, "message": None, "metrics": {}, "options": {},
           "versions": {"ocp_slosh": "0.1.0", "ocp_slosh_source": "000000000000"},
           "compute_time_s": 1.0, "host": "h:1", "finished_at": "t"}  # fmt: skip
    with sweep.Store(store) as db:
        db.add_tasks(short_tasks[1:2])
        assert db.put(old)
    with ThreadPoolExecutor(1) as pool, pytest.warns(UserWarning, match=r"holds 1 result\(s\) "
                                                     "made by other ocp-slosh code"):  # fmt: skip
        summary = sweep.run(short_tasks[:2], ["greedy"], [0.1], store, executor=pool,
                            progress=False)  # fmt: skip
    assert summary.other_code == 1 and summary.stored == 1 and summary.skipped == 1
    frame = sweep.read(store)
    new = frame[frame.task == short_tasks[0].id].versions.iloc[0]
    assert f'"ocp_slosh_source":"{source_fingerprint()}"' in new
    write_report(store, tmp_path / "report")
    text = (tmp_path / "report" / "report.md").read_text()
    assert "000000000000 (1)" in text and "more than one code state" in text


def test_success_shares_never_round_a_failure_away() -> None:
    assert [share_text(k, 200) for k in (0, 1, 104, 199, 200)] == [
        "0 %", "0.5 %", "52 %", "99.5 %", "100 %"]  # fmt: skip


# ---------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"methods": ["greedy", "bogus"]}, "methods must be among"),
        ({"methods": []}, "methods must be among"),
        ({"zetas": [0.1, -0.2]}, r"zetas must be finite numbers >= 0 \[m\], got \[0.1, -0.2\]"),
        ({"zetas": []}, "at least one corridor width"),
        ({"tasks": []}, "non-empty list of Task"),
        ({"tasks": "A"}, "non-empty list of Task"),
        ({"executor": 42}, "executor must be None"),
        ({"workers": 0}, "workers must be an integer >= 1, got 0"),
        # an option name the method's function does not take: before any task, not as one
        # error record per task that then locks the store for the corrected rerun
        (
            {"options": {"greedy": {"corridor_state": "shared"}}},
            r"run_receding: unknown option\(s\) \['corridor_state'\]",
        ),  # fmt: skip
        ({"executor": "localhost:8786"}, "tcp://HOST:PORT, got 'localhost:8786'"),
        # the offline plan's bad values too, and its own arguments count as expected names
        ({"options": {"offline": {"foo": 1}}}, r"\['foo'\]; expected among \['warm_start', 'ba"),
        ({"options": {"offline": {"backend": "foo"}}}, "backend must be one of"),
        ({"options": {"offline": {"warm_start": "bogus"}}}, "warm_start must be None, 'online'"),
        ({"options": {"offline": {"max_iter": -5}}}, "max_iter must be a whole number >= 0"),
        # and the receding controllers' values, on the first task (one error, not one a task)
        ({"options": {"greedy": {"solver": "gurobo"}}}, "unknown QP solver 'gurobo'"),
        ({"options": {"mpc": {"iterations": 3}}}, "iterations=3 is the QP count per step"),
    ],
)
def test_run_rejects_bad_input(kwargs, match, short_tasks, tmp_path) -> None:
    methods = list(kwargs.get("options", {})) or ["greedy"]
    args = {"tasks": short_tasks[:1], "methods": methods, "zetas": [0.1],
            "store": tmp_path / "s.sqlite", "progress": False, **kwargs}  # fmt: skip
    with pytest.raises(ValueError, match=match):
        sweep.run(**args)
    assert not (tmp_path / "s.sqlite").exists() or not sweep.Store(tmp_path / "s.sqlite").options()


def test_bad_stores_and_tasks(tmp_path, short_tasks) -> None:
    junk = tmp_path / "junk.sqlite"
    junk.write_text("not a database " * 100)
    with pytest.raises(ValueError, match="not an ocp-slosh sweep store"):
        sweep.run(short_tasks[:1], ["greedy"], [0.1], junk, progress=False)
    with pytest.raises(ValueError, match="is a folder"):
        sweep.run(short_tasks[:1], ["greedy"], [0.1], tmp_path, progress=False)
    if Path("/proc/self").is_dir():  # a place SQLite cannot open a file in (even as root)
        with pytest.raises(OSError, match="cannot open the sweep store '/proc/x.sqlite'"):
            sweep.Store("/proc/x.sqlite")
    # another program's database, or another schema: refused before anything is written
    foreign = tmp_path / "foreign.sqlite"
    with contextlib.closing(sqlite3.connect(foreign)) as db, db:
        db.execute("CREATE TABLE records (a)")
    with pytest.raises(ValueError, match=r"not an ocp-slosh sweep store: .* tables \['records'\]"):
        sweep.Store(foreign)
    with contextlib.closing(sqlite3.connect(foreign)) as db:
        assert [r[0] for r in db.execute("SELECT name FROM sqlite_master")] == ["records"]
        assert db.execute("PRAGMA user_version").fetchone()[0] == 0
    # a store's own tables at version 0 (older code killed between the tables and the
    # version): still a store
    ours = tmp_path / "ours.sqlite"
    sweep.Store(ours).close()
    with contextlib.closing(sqlite3.connect(ours)) as db:
        db.execute("PRAGMA user_version = 0")
    sweep.Store(ours).close()
    with pytest.raises(ValueError, match="does not exist"):
        sweep.read(tmp_path / "missing.sqlite")
    with pytest.raises(ValueError, match=r"tasks\[1\] and tasks\[0\] are the same task"):
        sweep.run([short_tasks[0]] * 2, ["greedy"], [0.1], tmp_path / "d.sqlite")
    with pytest.raises(ValueError, match="task q0 must have shape"):
        Task(q0=(0.0,) * 6, displacement=(0.0, 0.3, 0.0))
    with pytest.raises(ValueError, match="task dt=0.03 s does not divide t_f=1.0 s into whole"):
        Task(q0=(0.0,) * 7, displacement=(0.0, 0.3, 0.0), t_f=1.0, dt=0.03)
    with pytest.raises(ValueError, match=r"n \(number of tasks\) must be an integer in \[1, "):
        task_generator.generate(0)
    with pytest.raises(ValueError, match=r"low <= high, got \(0.5, 0.2\)"):
        task_generator.generate(1, length=(0.5, 0.2))
    bad_csv = tmp_path / "bad.csv"
    bad_csv.write_text("q1,q2\n0,0\n")
    with pytest.raises(ValueError, match=r"missing \['q3'"):
        tasks.load(bad_csv)
    bad_toml = tmp_path / "bad.toml"
    bad_toml.write_text("[[task]]\nq0 = [0, 0, 0, 0, 0, 0, 0]\ndisplacement = [0, 0, 1]\nT = 1\n")
    with pytest.raises(ValueError, match=r"task 1: unknown key\(s\) \['T'\]"):
        tasks.load(bad_toml)
    q0 = (0.0,) * 7
    # checked after the rounding a task is kept with (dt = 1e-7 was a ZeroDivisionError, a
    # radius of 1e-7 loaded and made every record an error)
    with pytest.raises(ValueError, match=r"task dt must be at least 5e-07 .* got 1e-07"):
        Task(q0=q0, displacement=(0.0, 0.3, 0.0), t_f=1.0, dt=1e-7)
    with pytest.raises(ValueError, match="task radius must be at least 5e-07"):
        Task(q0=q0, displacement=(0.0, 0.3, 0.0), radius=1e-7)
    # the generator keeps to its duration range (dt = 2 s made t_f = 6 s of a 1.5-3 s range)
    with pytest.raises(ValueError, match=r"duration \[s\] must start at 3 dt = 6 s"):
        task_generator.generate(2, seed=3, dt=2.0)
    with pytest.raises(ValueError, match="max_draws must be an integer >= 1, got -3"):
        task_generator.generate(1, max_draws=-3)
    for name, content, match in [
        ("list.toml", "task = [1, 2]\n", r"task 1: expected a \[\[task\]\] table, got 1"),
        ("utf16.toml", "[[task]]\n".encode("utf-16"), "not UTF-8 text"),
        ("dup.csv", "q1,q2,q3,q4,q5,q6,q7,dx,dy,dx\n", r"names \['dx'\] more than once"),
        ("extra.csv", "q1,q2,q3,q4,q5,q6,q7,dx,dy,dz\n" + "0," * 10 + "9\n",
         r"row 2: more values than the header's columns, \['9'\]"),
        ("short.csv", "q1,q2,q3,q4,q5,q6,q7,dx,dy,dz,dt\n" + "0," * 9 + "0\n",  # dt left out
         r"row 2: fewer values than the header's columns; no value for \['dt'\]"),
    ]:  # fmt: skip
        path = tmp_path / name
        path.write_bytes(content if isinstance(content, bytes) else content.encode())
        with pytest.raises(ValueError, match=match):
            tasks.load(path)


def test_missing_extra_names_it(monkeypatch) -> None:
    from ocp_slosh.sweep.deps import require

    monkeypatch.setitem(sys.modules, "tqdm", None)
    with pytest.raises(ImportError, match=r'pip install "ocp-slosh\[sweep\]"'):
        require("tqdm", "the progress bar")


# ---------------------------------------------------------------------------- CLI
@pytest.mark.parametrize(
    ("argv", "code", "text"),
    [
        (["sweep", "--tasks", "0", "--store", "s.sqlite"], 2, "expected a positive integer"),
        (["sweep", "--store", "s.sqlite"], 2, "one of the arguments --tasks --task-file"),
        (["sweep", "--tasks", "2", "--store", "s.sqlite", "--methods", "fast"], 2, "'fast'"),
        (["sweep", "--tasks", "2", "--store", "s.sqlite", "--length", "0.5"], 2, "LO,HI"),
        (["sweep", "--tasks", "2", "--store", "s", "--scheduler", "x:1"], 1, "tcp://HOST:PORT"),
        (["sweep", "--task-file", "none.csv", "--store", "s.sqlite"], 1, "does not exist"),
        (["sweep-report", "none.sqlite"], 1, "does not exist"),
        # generator options next to a task file were ignored without a word
        (
            ["sweep", "--task-file", "t.csv", "--store", "s.sqlite", "--seed", "3", "--dt", "0.02"],
            1,
            "--seed, --dt shape generated tasks (--tasks N)",
        ),  # fmt: skip
    ],
)
def test_cli_errors_are_one_line(argv, code, text, capsys, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(argv) == code
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and text in err[0] and "Traceback" not in err[0]


def test_cli_file_arguments_are_checked_before_any_work(tmp_path, capsys, monkeypatch) -> None:
    """A folder as --save-tasks failed with a bare "[Errno 21]" after the tasks were drawn, an
    empty --store named the current folder '.', and sweep-report of another program's
    database made an empty report folder and quoted its SQL: each is one line before any
    file is written."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "folder").mkdir()
    foreign = tmp_path / "foreign.sqlite"
    with contextlib.closing(sqlite3.connect(foreign)) as db, db:
        db.execute("CREATE TABLE x (a)")
    cases = [
        (["sweep", "--tasks", "1", "--store", "s.sqlite", "--save-tasks", "folder"],
         "--save-tasks 'folder' is a folder; expected a file path"),
        (["sweep", "--tasks", "1", "--store", ""], "--store '': expected a file name"),
        (["sweep-report", "foreign.sqlite"],
         "'foreign.sqlite' is not an ocp-slosh sweep store: an SQLite database with tables ['x']"),
    ]  # fmt: skip
    for argv, text in cases:
        assert main(argv) == 1, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and text in err[0] and "SELECT" not in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder", "foreign.sqlite"]


def test_cli_tiny_run_and_report(tmp_path, capsys, pool_and_dask, short_tasks) -> None:
    task_file = tasks.save_csv(short_tasks[:2], tmp_path / "two.csv")
    store = tmp_path / "tiny.sqlite"
    argv = ["sweep", "--task-file", str(task_file), "--methods", "greedy", "--zetas", "0.2",
            "--store", str(store), "--workers", "1", "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    assert "2 record(s) stored" in capsys.readouterr().out
    assert main(argv) == 0
    assert "0 record(s) stored" in capsys.readouterr().out  # a rerun skips what is done
    out = tmp_path / "report"
    assert main(["sweep-report", str(pool_and_dask[0]), "--out", ""]) == 1  # wrote to the default
    assert "--out '': expected a folder name" in capsys.readouterr().err
    assert main(["sweep-report", str(pool_and_dask[0]), "--out", str(out)]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"report.md", "gap_hist.png", "slosh.png", "failures.png", "gap_workspace.png"} <= names
    frame = sweep.read(pool_and_dask[0]).set_index(["task", "zeta", "method"]).objective
    gap = frame.xs("offline", level="method") - frame.xs("greedy", level="method")
    gap = gap.xs(0.3, level="zeta")
    text = (out / "report.md").read_text()
    assert f"| greedy | 0.3 | all | 20 | 20 | {gap.mean():.4f} |" in text


def test_source_fingerprint_does_not_depend_on_the_install_layout(tmp_path) -> None:
    """A wheel puts solvers/ and problems/ inside the package, the editable install beside it:
    the same source gives the same fingerprint either way (and a changed file another)."""
    import shutil

    from ocp_slosh.sweep.methods import source_fingerprint

    wheel = tmp_path / "site" / "ocp_slosh"
    ignore = shutil.ignore_patterns("__pycache__")
    shutil.copytree(Path(osl.__file__).parent, wheel, ignore=ignore)
    shutil.copytree(Path(osl.solvers.__file__).parent, wheel / "solvers", ignore=ignore)
    shutil.copytree(Path(osl.problems.__file__).parent, wheel / "problems", ignore=ignore)
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); import ocp_slosh.solvers; "
        "from ocp_slosh.sweep.methods import source_fingerprint as f; "
        "print(ocp_slosh.solvers.__file__.startswith(sys.argv[1]), f())"
    )
    run = [sys.executable, "-c", code, str(wheel.parent)]
    out = subprocess.run(run, capture_output=True, text=True, check=True).stdout.split()
    assert out == ["True", source_fingerprint()]
    changed = wheel / "solvers" / "receding.py"
    changed.write_text(changed.read_text(encoding="utf-8") + "# changed\n", encoding="utf-8")
    out = subprocess.run(run, capture_output=True, text=True, check=True).stdout.split()
    assert out[0] == "True" and out[1] != source_fingerprint()
