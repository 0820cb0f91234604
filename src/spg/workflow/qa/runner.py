"""Running the QA programme: the registry of tests, one run, its record and audit entry.

:func:`run_qa` runs the tests of a frequency (or the ones named) against a workflow context and
a :class:`~spg.workflow.qa.environment.QAEnvironment`, records the run with every result in the
records database (one transaction, one audit entry) and returns it.  A test that raises an SPG
error is recorded as failed with the error as its detail; one whose step the operator declined
(:class:`~spg.workflow.qa.environment.QANotRun`) is recorded as not run; nothing is skipped
silently and neither counts as passed.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from spg.config.qa import QATolerances
from spg.errors import InputError, SPGError
from spg.workflow.context import WorkflowContext
from spg.workflow.qa import annual, daily, monthly
from spg.workflow.qa.environment import QAEnvironment, QANotRun
from spg.workflow.qa.types import Frequency, QAContext, QAResult, QARun, QATest

__all__ = ["TESTS", "find_test", "run_qa", "select_tests"]

_D, _M, _A = Frequency.DAILY, Frequency.MONTHLY, Frequency.ANNUAL

#: Every QA test, in the order a run makes them.
TESTS: tuple[QATest, ...] = (
    QATest("calibration-rmse", _D, daily.calibration_rmse,
           "control frame re-intersected: RMS discrepancy from the survey", "TG-147"),
    QATest("calibration-worst", _D, daily.calibration_worst,
           "control frame re-intersected: the worst target", "TG-147"),
    QATest("static-position", _D, daily.static_position,
           "phantom at rest: its hidden target located against the truth", "TG-302, TG-147"),
    QATest("static-rotation", _D, daily.static_rotation,
           "phantom at rest: its orientation against the truth", "TG-302"),
    QATest("interlock", _D, daily.interlock_hold,
           "a commanded hold opens the relay; the read-back confirms it", "TG-142"),
    QATest("dynamic-localisation", _M, monthly.dynamic_localisation,
           "chair moves the phantom along a known trajectory; tracked vs known", "TG-302"),
    QATest("beam-hold-latency", _M, monthly.beam_hold_latency,
           "true crossing of the tolerance to the relay opening (median/p99/worst)", "TG-142"),
    QATest("camera-stability", _M, monthly.camera_stability,
           "each camera resected afresh vs its accepted calibration, at the isocentre",
           "TG-147"),
    QATest("interlock-faults", _A, annual.interlock_faults,
           "every injected fault ends with the beam off", "TG-142"),
    QATest("end-to-end", _A, annual.end_to_end,
           "hidden target positioned by the full chain: its true error", "MPPG 9.a"),
)  # fmt: skip


def find_test(name: str) -> QATest:
    """The test called ``name`` (:class:`InputError` listing the names otherwise)."""
    for test in TESTS:
        if test.name == name:
            return test
    known = ", ".join(t.name for t in TESTS)
    raise InputError(f"no QA test {name!r} (tests: {known})", field="--test")


def select_tests(frequency: Frequency, names: Sequence[str] = ()) -> tuple[QATest, ...]:
    """The tests of ``frequency``, or those of ``names`` (which must be of that frequency)."""
    if not names:
        return tuple(t for t in TESTS if t.frequency is frequency)
    chosen = []
    for n in names:
        test = find_test(n)
        if test.frequency is not frequency:
            raise InputError(
                f"QA test {n!r} is one of the {test.frequency.value} tests, not {frequency.value}",
                field="--test",
            )
        chosen.append(test)
    return tuple(chosen)


def run_qa(
    ctx: WorkflowContext,
    env: QAEnvironment,
    frequency: Frequency,
    *,
    tests: Sequence[str] = (),
    tolerances: QATolerances | None = None,
    progress: Callable[[QATest, QAResult], None] | None = None,
) -> QARun:
    """Run the QA tests of ``frequency`` (or the ones named), record the run, return it.

    Parameters
    ----------
    ctx : WorkflowContext
        The room, its records and the current calibrations.
    env : QAEnvironment
        What the room offers beyond the context (phantom, relay witness, …).
    frequency : Frequency
    tests : sequence of str, optional
        Only these tests (of ``frequency``).
    tolerances : QATolerances, optional
        Default: ``QATolerances()`` (``room.toml``'s ``[qa]`` comes through the caller).
    progress : callable, optional
        Called after each test with its result.

    Returns
    -------
    QARun
        Recorded (``run_id``) with who, when, the room, every value and pass/fail.
    """
    chosen = select_tests(frequency, tests)
    qa = QAContext(ctx, env, tolerances if tolerances is not None else QATolerances())
    results = []
    for test in chosen:
        try:
            result = test.run(qa)
        except QANotRun as exc:
            result = QAResult.not_run(test.name, str(exc))
        except SPGError as exc:
            result = QAResult.failed(test.name, 0.0, "", f"the test could not run: {exc}")
        results.append(result)
        if progress is not None:
            progress(test, result)
    run_id = ctx.store.record_qa_run(
        frequency=frequency.value,
        room=env.room_name,
        operator=ctx.operator,
        simulated=env.simulated,
        results=[r.to_json() for r in results],
    )
    record = ctx.store.qa_run(run_id)
    return QARun(run_id, frequency, tuple(results), env.room_name, ctx.operator, record.created_at)
