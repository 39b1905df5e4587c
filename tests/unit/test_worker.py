"""The job process: results, errors and a dead child come back; it runs below the node; it
ends with the node; the built-in LQG designs in it exactly what it designs inline."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from functools import partial

import numpy as np
import pytest

from controller.api import ControllerSetup
from controller.excitation import multisine_plan
from controller.lqg_controller import LqgController
from controller.session import ControllerSession, SessionConfig
from controller.worker import CHILD_NICE, JobError, JobProcess
from sim.plant import Plant
from sim.vehicle import default_vehicle


@pytest.fixture(scope="module")
def jobs():
    p = JobProcess()
    yield p
    p.close()


def _wait(p: JobProcess, timeout: float = 30.0):
    return p.result(timeout)


def test_a_job_returns_its_value_and_the_next_job_runs(jobs: JobProcess) -> None:
    jobs.submit(partial(divmod, 17, 5))
    assert jobs.busy
    assert _wait(jobs) == (True, (3, 2))
    assert not jobs.busy
    jobs.submit(partial(np.linalg.solve, np.diag([2.0, 4.0]), np.array([1.0, 1.0])))
    ok, x = _wait(jobs)
    assert ok and np.allclose(x, [0.5, 0.25])


def test_a_running_job_reports_not_done_without_blocking(jobs: JobProcess) -> None:
    jobs.submit(partial(time.sleep, 0.5))
    t0 = time.monotonic()
    assert jobs.result(0.0) == (False, None)
    assert time.monotonic() - t0 < 0.2
    with pytest.raises(RuntimeError, match="still running"):
        jobs.submit(partial(divmod, 1, 1))
    assert _wait(jobs) == (True, None)


def test_a_failing_job_raises_its_message_in_one_line(jobs: JobProcess) -> None:
    jobs.submit(partial(int, "x\ny"))
    with pytest.raises(JobError, match=r"invalid literal for int\(\) with base 10: 'x\\ny'"):
        _wait(jobs)
    jobs.submit(partial(divmod, 4, 2))  # the child serves on
    assert _wait(jobs) == (True, (2, 0))


def test_a_job_that_does_not_pickle_is_an_error_and_the_child_serves_on(
        jobs: JobProcess) -> None:
    jobs.submit(lambda: 1)  # a lambda does not pickle
    with pytest.raises(JobError, match="could not be sent"):
        _wait(jobs)
    jobs.submit(partial(divmod, 9, 4))
    assert _wait(jobs) == (True, (2, 1))


def test_a_job_built_in_the_helper_thread_runs_and_its_failure_is_reported(
        jobs: JobProcess) -> None:
    jobs.submit(partial(partial, divmod, 7, 3), build=True)  # builds partial(divmod, 7, 3)
    assert _wait(jobs) == (True, (2, 1))
    jobs.submit(partial(int, "not a job"), build=True)
    with pytest.raises(JobError, match="invalid literal"):
        _wait(jobs)


def test_the_child_runs_below_the_node() -> None:
    p = JobProcess(nice=CHILD_NICE)
    try:
        p.submit(partial(os.nice, 0))
        ok, niceness = _wait(p)
        assert ok and niceness == min(os.nice(0) + CHILD_NICE, 19)
        p.submit(partial(os.sched_getscheduler, 0))
        assert _wait(p) == (True, os.SCHED_OTHER)
    finally:
        p.close()


@pytest.mark.parametrize(("clock", "extra"), [("realtime", CHILD_NICE), ("lockstep", 0)])
def test_the_lqg_s_child_yields_only_to_a_real_time_loop(clock: str, extra: int) -> None:
    """A lockstep plant waits for each answer: the design need not run below the loop."""
    ctrl = LqgController(ControllerSetup(clock=clock), background=True)
    try:
        assert ctrl._jobs is not None
        ctrl._jobs.submit(partial(os.nice, 0))
        assert _wait(ctrl._jobs) == (True, min(os.nice(0) + extra, 19))
    finally:
        ctrl.close()


def test_a_dead_child_is_an_error_not_a_hang() -> None:
    p = JobProcess()
    try:
        p.submit(partial(os._exit, 3))
        with pytest.raises(JobError, match=r"job process is gone.*exit code"):
            _wait(p, 10.0)
    finally:
        p.close()


def test_close_abandons_a_running_job() -> None:
    p = JobProcess()
    p.submit(partial(time.sleep, 60))
    t0 = time.monotonic()
    p.close()
    assert time.monotonic() - t0 < 5
    with pytest.raises(ProcessLookupError):
        os.kill(p.pid, 0)


PARENT = """
import sys, time
from functools import partial
from controller.worker import JobProcess
p = JobProcess()
p.submit(partial(time.sleep, 60))
print(p.pid, flush=True)
time.sleep(60)
"""


def test_the_child_ends_when_its_node_is_killed() -> None:
    parent = subprocess.Popen([sys.executable, "-c", PARENT], stdout=subprocess.PIPE, text=True)
    try:
        assert parent.stdout is not None
        child = int(parent.stdout.readline())
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(10)
        end = time.monotonic() + 10
        while time.monotonic() < end:
            try:
                os.kill(child, 0)
            except ProcessLookupError:
                break
            time.sleep(0.1)
        else:
            os.kill(child, signal.SIGKILL)
            pytest.fail(f"job process {child} outlived its killed parent by 10 s")
    finally:
        if parent.poll() is None:
            parent.kill()


RATE = 500.0


def test_the_lqg_designs_in_the_child_what_it_designs_inline() -> None:
    """A short campaign on the plant, once inline and once with the job process: the phases go
    through identifying and designing, and the two gains are the same numbers."""
    plan = multisine_plan(RATE, period_s=2.048, n_periods=3, lead_in_s=2.0, calibration_s=0.5,
                          seed=4)
    nominal = default_vehicle().params
    gains = []
    for background in (False, True):
        ctrl = LqgController(ControllerSetup(rate_hz=RATE, nominal=nominal),
                             background=background,
                             session_config=SessionConfig(rate_hz=RATE, nominal=nominal))
        ctrl.session = ControllerSession(ctrl.session.config, plan)
        ctrl.new_sequence("campaign")
        plant = Plant(default_vehicle(), rate_hz=RATE, seed=2)
        phases, f, v = [ctrl.phase], np.zeros(4), np.zeros(4)
        try:
            k, end = 0, time.monotonic() + 120
            while ctrl.phase != "closed_loop" and time.monotonic() < end:  # as a node ticks on
                cmd = ctrl.on_sample(k, plant.tick(v, f))
                f, v, k = cmd.forces, cmd.post_vel, k + 1
                if ctrl.phase != phases[-1]:
                    phases.append(ctrl.phase)
                if k > plan.n_samples:
                    time.sleep(0.002)
            assert ctrl.phase == "closed_loop", ctrl.error
        finally:
            ctrl.close()
        expected = ["calibrating", "exciting", "identifying", "designing"][:3 + background]
        assert phases[:len(expected)] == expected
        assert ctrl.session.lqg is not None
        gains.append(ctrl.session.lqg.K)
    np.testing.assert_allclose(gains[1], gains[0], rtol=1e-9, atol=0)


def test_background_work_runs_off_the_caller_and_its_error_comes_back_at_wait() -> None:
    from controller.background import Background

    bg, done = Background("test"), []
    t0 = time.monotonic()
    bg.start(lambda: (time.sleep(0.3), done.append(1)))
    assert time.monotonic() - t0 < 0.2 and not done  # the caller did not wait
    bg.wait()
    assert done == [1]

    def fails() -> None:
        raise OSError("disk full")

    bg.start(fails)
    with pytest.raises(OSError, match="disk full"):
        bg.wait()
    bg.wait()  # reported once
