"""The execution layer (lfd_drake.execution): the same seeded jobs give the same
results serially, in 2 local processes and on a local Ray instance; a job that
raises or kills its worker is reported with its seed while the rest complete;
resume skips finished jobs and re-runs failed ones."""

from __future__ import annotations

import argparse
import os
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest

from lfd_drake.cli.options import EXECUTION_TITLE, add_options, from_args
from lfd_drake.execution import Job, read_journal, run_jobs, worker_cache
from lfd_drake.experiments.settings import Execution

TESTS_DIR = str(Path(__file__).resolve().parent)


def _pendulum_diagram():
    from pydrake.examples import PendulumPlant
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    plant = builder.AddSystem(PendulumPlant())
    builder.ExportInput(plant.get_input_port(), "tau")
    return builder.Build()


def simulate_pendulum(seed: int, seconds: float = 0.5) -> dict:
    """A real Drake simulation from a seeded initial state, plus a seeded draw."""
    from pydrake.systems.analysis import Simulator

    rng = np.random.default_rng(seed)
    diagram = worker_cache("pendulum", _pendulum_diagram)  # built once per worker
    context = diagram.CreateDefaultContext()
    diagram.get_input_port(0).FixValue(context, [float(rng.uniform(-0.5, 0.5))])
    context.SetContinuousState(rng.uniform(-1.0, 1.0, size=2))
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(seconds)
    return {
        "state": context.get_continuous_state_vector().CopyToVector(),
        "draw": rng.normal(size=3),
        "pid": os.getpid(),
    }


def failing_job(seed: int) -> None:
    raise ValueError(f"diverged at seed {seed}")


def crashing_job(seed: int) -> None:
    os._exit(3)


def exiting_job(seed: int) -> None:
    sys.exit(2)


def nested_job(seeds: list[int]) -> dict:
    """A job that runs its own local batch (e.g. rollouts inside an RL run)."""
    inner = run_jobs(_pendulum_jobs(seeds), backend="local", workers=2)
    return {"pid": os.getpid(), "inner": [r.value for r in inner]}


def counted_job(seed: int, log_dir: str, fail_flag: str = "") -> int:
    """Leaves one file per call in ``log_dir`` (proves which jobs ran); raises while
    ``fail_flag`` exists."""
    Path(log_dir, f"{seed}_{uuid.uuid4().hex}").touch()
    if fail_flag and Path(fail_flag).exists():
        raise RuntimeError(f"flagged seed {seed}")
    return seed * seed


def _calls(log_dir: Path) -> dict[int, int]:
    out: dict[int, int] = {}
    for p in log_dir.iterdir():
        s = int(p.name.split("_")[0])
        out[s] = out.get(s, 0) + 1
    return out


def _pendulum_jobs(seeds) -> list[Job]:
    return [Job(f"pend/{s}", simulate_pendulum, {"seed": s}, seed=s) for s in seeds]


def _assert_same(results, reference) -> None:
    assert [r.key for r in results] == [r.key for r in reference]
    for r, ref in zip(results, reference, strict=True):
        assert r.ok, (r.key, r.error)
        np.testing.assert_array_equal(r.value["state"], ref.value["state"])
        np.testing.assert_array_equal(r.value["draw"], ref.value["draw"])


@pytest.fixture(scope="module")
def serial_reference():
    results = run_jobs(_pendulum_jobs(range(4)))
    # The pendulum really moved (not a stub) and different seeds differ.
    states = np.array([r.value["state"] for r in results])
    assert np.all(np.isfinite(states))
    assert len({tuple(s) for s in states.round(6)}) == 4
    return results


def test_serial_reports_failures_with_seed(serial_reference):
    jobs = _pendulum_jobs([0, 1]) + [Job("bad", failing_job, {"seed": 7}, seed=7)]
    res = run_jobs(jobs)
    assert [r.ok for r in res] == [True, True, False]
    assert res[2].seed == 7 and res[2].key == "bad"
    assert res[2].error == "ValueError: diverged at seed 7"
    assert any("failing_job" in line for line in res[2].traceback)
    _assert_same(res[:2], serial_reference[:2])


@pytest.mark.parametrize("backend", ["serial", "local"])
def test_a_stop_inside_a_job_ends_the_run_and_propagates(tmp_path, backend):
    # SystemExit (SIGTERM via exit_on_sigterm, sys.exit) is a stop, not a job
    # failure: the run ends there, what finished before it is journaled.
    journal = tmp_path / "journal.jsonl"
    jobs = _pendulum_jobs([0]) + [Job("exit", exiting_job, {"seed": 8}, seed=8)]
    with pytest.raises(SystemExit) as info:
        run_jobs(jobs, backend=backend, workers=1, resume=journal)
    assert info.value.code == 2
    if backend == "serial":
        assert list(read_journal(journal)) == ["pend/0"]


def test_local_two_workers_same_results_and_survives_crash(serial_reference):
    jobs = (
        _pendulum_jobs([0, 1])
        + [Job("bad", failing_job, {"seed": 7}, seed=7)]
        + [Job("crash", crashing_job, {"seed": 9}, seed=9)]
        + _pendulum_jobs([2, 3])
        + [Job("nested", nested_job, {"seeds": [0, 1]})]
    )
    res = {r.key: r for r in run_jobs(jobs, backend="local", workers=2)}
    _assert_same([res[f"pend/{s}"] for s in range(4)], serial_reference)
    # A batch inside a worker runs serially there (no pool of pools), same numbers.
    nested = res["nested"].value
    assert [v["pid"] for v in nested["inner"]] == [nested["pid"]] * 2
    for v, ref in zip(nested["inner"], serial_reference[:2], strict=True):
        np.testing.assert_array_equal(v["state"], ref.value["state"])
    assert res["bad"].error == "ValueError: diverged at seed 7"
    assert res["bad"].seed == 7
    assert res["crash"].error == "WorkerCrashed: exit code 3"
    assert res["crash"].seed == 9
    # Ran in worker processes, not here.
    assert all(res[f"pend/{s}"].value["pid"] != os.getpid() for s in range(4))


def test_ray_local_instance_same_results_and_failures(serial_reference, monkeypatch):
    ray = pytest.importorskip("ray")
    # Ray's workers import this module by name: put it on their path.
    path = os.environ.get("PYTHONPATH", "")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in (TESTS_DIR, path) if p))
    assert not ray.is_initialized()
    jobs = (
        _pendulum_jobs(range(4))
        + [Job("bad", failing_job, {"seed": 7}, seed=7)]
        + [Job("crash", crashing_job, {"seed": 9}, seed=9)]
    )
    res = run_jobs(jobs, backend="ray", workers=2)  # ray.init(num_cpus=2)
    assert not ray.is_initialized()  # the instance it started is shut down
    _assert_same(res[:4], serial_reference)
    assert res[4].error == "ValueError: diverged at seed 7" and res[4].seed == 7
    assert res[5].error.startswith("WorkerCrashed:") and res[5].seed == 9


def test_resume_skips_finished_and_reruns_failed(tmp_path):
    log = tmp_path / "calls"
    log.mkdir()
    flag = tmp_path / "fail_seed_2"
    flag.touch()
    journal = tmp_path / "journal.jsonl"

    def jobs():
        return [
            Job(
                f"sq/{s}",
                counted_job,
                {"seed": s, "log_dir": str(log), "fail_flag": str(flag) * (s == 2)},
                seed=s,
            )
            for s in range(4)
        ]

    first = run_jobs(jobs(), resume=journal)
    assert [r.ok for r in first] == [True, True, False, True]
    assert first[2].error == "RuntimeError: flagged seed 2"
    assert _calls(log) == {0: 1, 1: 1, 2: 1, 3: 1}
    assert set(read_journal(journal)) == {"sq/0", "sq/1", "sq/2", "sq/3"}

    # A run killed mid-write leaves a torn last line: skipped with a warning.
    with open(journal, "ab") as f:
        f.write(b'{"key": "sq/9", "seed": 9, "err')
    flag.unlink()
    with pytest.warns(RuntimeWarning, match="torn"):
        second = run_jobs(jobs(), backend="local", workers=2, resume=journal)
    assert [r.value for r in second] == [0, 1, 4, 9]
    assert [r.resumed for r in second] == [True, True, False, True]
    # Only the failed job ran again.
    assert _calls(log) == {0: 1, 1: 1, 2: 2, 3: 1}

    with pytest.warns(RuntimeWarning, match="torn"):
        third = run_jobs(jobs(), resume=journal)
    assert all(r.resumed and r.ok for r in third)
    assert _calls(log) == {0: 1, 1: 1, 2: 2, 3: 1}


def test_bad_arguments_and_cli_options():
    job = Job("a", counted_job, {"seed": 0, "log_dir": "."})
    with pytest.raises(ValueError, match="given twice"):
        run_jobs([job, job])
    with pytest.raises(ValueError, match="backend must be one of"):
        run_jobs([job], backend="threads")
    with pytest.raises(ValueError, match="for the ray backend"):
        run_jobs([job], backend="local", address="auto")

    # The command line's options (the Execution settings, as `lfd-drake record`
    # declares them) choose the backend.
    parser = argparse.ArgumentParser()
    add_options(parser, Execution, title=EXECUTION_TITLE, defaults=True)

    def options(argv: list[str]) -> dict:
        return from_args(Execution, parser.parse_args(argv)).execution()

    assert options(["--jobs", "2"]) == {
        "backend": "local",
        "workers": 2,
        "address": None,
    }
    assert options([]) == {"backend": "serial", "workers": 1, "address": None}
    opts = options(["--address", "auto"])
    assert opts == {"backend": "ray", "workers": 1, "address": "auto"}
    with pytest.raises(SystemExit):  # the option's bound: an argparse error
        options(["--workers", "0"])
    with pytest.raises(ValueError, match="workers must be >= 1"):
        Execution(workers=0).execution()


_SIGTERM_SCRIPT = """
import pathlib, sys, time
from lfd_drake.execution import Job, exit_on_sigterm, run_jobs

def nap(mark, seconds):
    pathlib.Path(mark).write_text("started")
    time.sleep(seconds)

exit_on_sigterm()
marks = sys.argv[1]
run_jobs(  # two running, six waiting in the pool's queue
    [Job(f"nap{i}", nap, {"mark": f"{marks}/{i}", "seconds": 300}) for i in range(8)],
    backend="local",
    workers=2,
)
"""


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc")
def test_sigterm_stops_a_local_run_and_its_workers(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    err = tmp_path / "stderr.txt"
    marks = tmp_path / "marks"
    marks.mkdir()
    with err.open("w") as stderr:  # the child keeps its own copy of the handle
        proc = subprocess.Popen(
            [sys.executable, "-c", _SIGTERM_SCRIPT, str(marks)], stderr=stderr
        )
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while len(list(marks.iterdir())) < 2:  # two jobs running in workers
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.2)
        workers = _children(proc.pid)
        assert len(workers) >= 2
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=60) == 128 + signal.SIGTERM
        deadline = time.monotonic() + 30
        while any(_alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not any(_alive(w) for w in workers)  # not left running, orphaned
        # A clean stop: no traceback of the pool's manager thread (loky drops the
        # waiting jobs' work items, then looks one up again).
        assert "Traceback" not in err.read_text(), err.read_text()
    finally:  # nothing left behind, even when the test fails
        proc.kill()
        proc.wait()
        for w in workers:
            if _alive(w):
                os.kill(w, signal.SIGKILL)
