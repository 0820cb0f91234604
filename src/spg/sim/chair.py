"""The simulated chair controller (§7.4, §8.4.4) and its in-process :class:`Chair` driver.

:class:`ChairModel` is the controller: it answers the messages of
:mod:`spg.devices.chair_protocol`, moves its axes at a configurable speed on an injected clock,
and knows the TRUE pose of the patient support, which differs from the encoder pose by the load
deformation (:class:`~spg.room.chair.LoadDeformation`) and a small per-move repeatability error.
Simulated cameras render the head with :meth:`ChairModel.true_patient_points`.

:class:`SimulatedChair` drives a model directly, without a wire, for fast tests and the demo;
:mod:`spg.sim.chair_pty` serves the same model on a pseudo-terminal.
"""

from __future__ import annotations

import enum
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from spg.devices.chair_protocol import (
    Ack,
    ChairErrorCode,
    ChairMessage,
    ChairRejected,
    ChairState,
    Done,
    Fail,
    HostMessage,
    Move,
    Nak,
    PositionQuery,
    PositionReport,
    Reset,
    StatusQuery,
    StatusReport,
    Stop,
    Zero,
    motion_from_move,
    move_from_motion,
)
from spg.devices.protocols import ChairMoveResult, ChairStatus
from spg.errors import DeviceFault, InputError
from spg.geometry.motion import PatientMotion
from spg.geometry.rotation import rot_x, rot_y, rot_z
from spg.geometry.validate import FloatArray, as_array
from spg.room.chair import (
    ChairAxes,
    ChairGeometry,
    LoadDeformation,
    beam_from_patient,
    check_limits,
    quantise,
    solve_axes,
)

__all__ = ["ChairFault", "ChairModel", "SimulatedChair"]

# Largest translation (mm) and rotation (degrees) a single MOVE may carry.
_MAX_TRANSLATION_MM = 2000.0
_MAX_ROTATION_DEG = 360.0
# Repeatability of a move, 1σ: well below the resolution (§7.4: relative moves are better).
_REPEAT_MM = 0.005
_REPEAT_DEG = 0.003


class ChairFault(enum.Enum):
    """Faults the simulated controller can be told to produce (for fault tests)."""

    NONE = "none"
    DRIVE = "drive"  #: the next move stops half-way with ``FAIL E_DRIVE``


@dataclass(frozen=True)
class _ActiveMove:
    seq: int
    start: ChairAxes
    target: ChairAxes
    t0: float
    duration_s: float
    dropped_roll_deg: float
    fail_at_s: float | None
    overshoot: float = 0.0


# An overshooting controller runs past the target by ``overshoot`` of the move and returns to it
# in this fraction of the nominal move time (the QA defect of docs/QA.md).
_SETTLE_FRACTION = 0.5


def _progress(move: _ActiveMove, elapsed_s: float) -> float:
    """Fraction of the way from start to target after ``elapsed_s`` (> 1 while overshooting)."""
    if move.duration_s == 0:
        return 1.0
    if move.overshoot == 0.0:
        return min(max(elapsed_s / move.duration_s, 0.0), 1.0)
    nominal = move.duration_s / (1.0 + _SETTLE_FRACTION)
    tau = max(elapsed_s / nominal, 0.0)
    if tau <= 1.0:
        return tau * (1.0 + move.overshoot)
    back = min((tau - 1.0) / _SETTLE_FRACTION, 1.0)
    return 1.0 + move.overshoot * (1.0 - back)


def _interpolate(a: ChairAxes, b: ChairAxes, f: float) -> ChairAxes:
    va, vb = a.as_tuple(), b.as_tuple()
    return ChairAxes(*(x + f * (y - x) for x, y in zip(va, vb, strict=True)))


class ChairModel:
    """The chair controller's behaviour: protocol rules, motion timing and true pose.

    Parameters
    ----------
    geometry : ChairGeometry, optional
        Kinematics and limits.
    rng : numpy.random.Generator, optional
        Draws the chair's load deformation once and a repeatability error per move;
        ``np.random.default_rng(0)`` when omitted.
    load_kg : float
        Seated patient's mass (70 kg: the thesis' ±0.5 mm, ±0.5° figures).
    zero : ChairAxes, optional
        The configured "zero" position that ``ZERO`` drives to (§8.3).
    start : ChairAxes, optional
        Axes at power-on; ``zero`` when omitted.
    speed_mm_s, speed_deg_s : float
        Axis speeds; all axes move together and arrive together.
    clock : callable, optional
        Monotonic seconds; inject a fake clock in tests.
    overshoot : float
        A faulty controller: every move runs past its target by this fraction of the move and
        comes back (0 for a healthy chair; the QA defect ``chair-overshoot``).

    Notes
    -----
    Thread-safe: the serving thread and camera threads may call it concurrently.
    """

    def __init__(
        self,
        geometry: ChairGeometry | None = None,
        *,
        rng: np.random.Generator | None = None,
        load_kg: float = 70.0,
        zero: ChairAxes | None = None,
        start: ChairAxes | None = None,
        speed_mm_s: float = 20.0,
        speed_deg_s: float = 3.0,
        clock: Callable[[], float] = time.monotonic,
        overshoot: float = 0.0,
    ) -> None:
        self.geometry = geometry or ChairGeometry()
        if not 0.0 <= overshoot <= 1.0:
            raise InputError(f"must be within [0, 1], got {overshoot}", field="overshoot")
        self.overshoot = float(overshoot)
        if not (speed_mm_s > 0 and speed_deg_s > 0):
            raise InputError("chair speeds must be positive", field="speed")
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self.deformation = LoadDeformation.draw(self._rng, load_kg)
        self.zero = quantise(zero or ChairAxes(), self.geometry)
        for name, axes in (("zero", self.zero), ("start", start)):
            if axes is None:
                continue
            problems = check_limits(quantise(axes, self.geometry), self.geometry)
            if problems:
                raise InputError("; ".join(problems), field=name)
        self._axes = quantise(start or self.zero, self.geometry)
        self._speed_mm_s = float(speed_mm_s)
        self._speed_deg_s = float(speed_deg_s)
        self._clock = clock
        self._lock = threading.RLock()
        self._state = ChairState.IDLE
        self._last_seq = 0
        self._move: _ActiveMove | None = None
        self._repeat = np.eye(4)
        self._fault = ChairFault.NONE
        self._outbox: list[ChairMessage] = []

    # -- protocol ------------------------------------------------------------------------------

    def handle(self, message: HostMessage) -> list[ChairMessage]:
        """Answer one host message; returns the immediate replies (``DONE`` comes from poll)."""
        with self._lock:
            self._advance()
            replies, self._outbox = self._outbox, []
            match message:
                case PositionQuery():
                    replies.append(PositionReport(message.seq, self._current(), self._state))
                case StatusQuery():
                    replies.append(StatusReport(message.seq, self._state, self._last_seq))
                case Stop():
                    replies.append(Ack(message.seq))
                    self._halt(ChairErrorCode.STOPPED, "emergency stop")
                    replies += self._outbox
                    self._outbox = []
                case Reset() | Move() | Zero():
                    replies.append(self._action(message))
                case _:
                    raise TypeError(f"not a host message: {message!r}")
            return replies

    def poll(self) -> list[ChairMessage]:
        """Replies that became due since the last call (``DONE`` or ``FAIL`` of a move)."""
        with self._lock:
            self._advance()
            replies, self._outbox = self._outbox, []
            return replies

    def inject(self, fault: ChairFault) -> None:
        """Arrange a fault for the next move (see :class:`ChairFault`)."""
        with self._lock:
            self._fault = fault

    def _action(self, message: Reset | Move | Zero) -> ChairMessage:
        if message.seq <= self._last_seq:
            return Nak(
                message.seq,
                ChairErrorCode.SEQ,
                f"sequence {message.seq} not above last accepted {self._last_seq}; not executed",
            )
        if isinstance(message, Reset):
            self._last_seq = message.seq
            if self._state is ChairState.STOPPED:
                self._state = ChairState.IDLE
            return Ack(message.seq)
        if self._state is ChairState.MOVING:
            return Nak(message.seq, ChairErrorCode.BUSY, f"move {self._last_seq} in progress")
        if self._state is ChairState.STOPPED:
            return Nak(message.seq, ChairErrorCode.STOPPED, "emergency stop latched; RESET first")
        if isinstance(message, Zero):
            target, dropped = self.zero, 0.0
        else:
            rejected = self._check_move(message)
            if rejected is not None:
                return rejected
            solution = solve_axes(motion_from_move(message), self._axes, self.geometry)
            target, dropped = quantise(solution.axes, self.geometry), solution.dropped_roll_deg
        problems = check_limits(target, self.geometry)
        if problems:
            return Nak(message.seq, ChairErrorCode.LIMIT, "; ".join(problems))
        self._start_move(message.seq, target, dropped)
        return Ack(message.seq)

    def _check_move(self, message: Move) -> Nak | None:
        if any(abs(v) > _MAX_TRANSLATION_MM for v in message.translation_mm) or any(
            abs(v) > _MAX_ROTATION_DEG
            for v in (message.alpha_deg, message.beta_deg, message.gamma_deg or 0.0)
        ):
            return Nak(
                message.seq,
                ChairErrorCode.RANGE,
                f"translations must be within ±{_MAX_TRANSLATION_MM:.0f} mm and rotations "
                f"within ±{_MAX_ROTATION_DEG:.0f} deg",
            )
        if (message.gamma_deg or 0.0) != 0.0 and not self.geometry.has_roll_axis:
            return Nak(
                message.seq,
                ChairErrorCode.NO_GAMMA,
                "this chair has no rotation about the beam axis",
            )
        return None

    # -- motion --------------------------------------------------------------------------------

    def _start_move(self, seq: int, target: ChairAxes, dropped: float) -> None:
        start = self._axes
        d = np.subtract(target.as_tuple(), start.as_tuple())
        duration = max(
            float(np.max(np.abs(d[:3]))) / self._speed_mm_s,
            float(np.max(np.abs(d[3:]))) / self._speed_deg_s,
        )
        if self.overshoot > 0.0:
            duration *= 1.0 + _SETTLE_FRACTION
        fail_at = 0.5 * duration if self._fault is ChairFault.DRIVE else None
        self._fault = ChairFault.NONE
        now = self._clock()
        self._move = _ActiveMove(
            seq, start, target, now, duration, dropped, fail_at, self.overshoot
        )
        self._last_seq = seq
        self._state = ChairState.MOVING

    def _current(self) -> ChairAxes:
        move = self._move
        if move is None:
            return self._axes
        f = _progress(move, self._clock() - move.t0)
        return quantise(_interpolate(move.start, move.target, f), self.geometry)

    def _advance(self) -> None:
        """Finish (or fail) the running move when its time has come; replies go to the outbox."""
        move = self._move
        if move is None:
            return
        elapsed = self._clock() - move.t0
        if move.fail_at_s is not None and elapsed >= move.fail_at_s:
            self._halt(ChairErrorCode.DRIVE, "drive fault: axis stalled")
            return
        if elapsed < move.duration_s:
            return
        self._axes = move.target
        self._move = None
        self._state = ChairState.IDLE
        self._repeat = self._repeatability()
        self._outbox.append(Done(move.seq, self._axes, move.dropped_roll_deg))

    def _halt(self, code: ChairErrorCode, detail: str) -> None:
        move = self._move
        if move is not None:
            self._axes = self._current()
            self._move = None
            self._outbox.append(Fail(move.seq, code, detail))
        self._state = ChairState.STOPPED

    def _repeatability(self) -> FloatArray:
        dt = self._rng.normal(0.0, _REPEAT_MM, size=3)
        da = np.radians(self._rng.normal(0.0, _REPEAT_DEG, size=3))
        M = np.eye(4)
        M[:3, :3] = rot_y(da[0]) @ rot_x(da[1]) @ rot_z(da[2])
        M[:3, 3] = dt
        return M

    # -- power cycles ----------------------------------------------------------------------------

    def resting(self) -> tuple[ChairAxes, FloatArray]:
        """Where the idle chair rests: its axes and the last move's repeatability error (4×4).

        With :meth:`rest_at`, this carries the chair over a power cycle (the simulated room's
        state between commands, docs/WORKFLOW.md).

        Raises
        ------
        InputError
            While a move runs.
        """
        with self._lock:
            self._advance()
            if self._move is not None:
                raise InputError("the chair is moving", field="chair")
            return self._axes, self._repeat.copy()

    def rest_at(self, axes: ChairAxes, repeat: FloatArray | None = None) -> None:
        """Put the idle chair at ``axes`` (within its limits), with that repeatability error.

        Raises
        ------
        InputError
            Axes outside the limits, a bad 4×4 matrix, or a move running.
        """
        axes = quantise(axes, self.geometry)
        problems = check_limits(axes, self.geometry)
        if problems:
            raise InputError("; ".join(problems), field="axes")
        matrix = np.eye(4) if repeat is None else as_array(repeat, (4, 4), "repeat").copy()
        rotation = matrix[:3, :3]
        if not (
            np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-9)
            and np.allclose(matrix[3], [0, 0, 0, 1])
            and np.all(np.abs(matrix[:3, 3]) < 1.0)
        ):
            raise InputError("not a small rigid repeatability error", field="repeat")
        with self._lock:
            self._advance()
            if self._move is not None:
                raise InputError("the chair is moving", field="chair")
            self._axes = axes
            self._repeat = matrix

    # -- truth ---------------------------------------------------------------------------------

    @property
    def axes(self) -> ChairAxes:
        """The encoder readings now (interpolated during a move)."""
        with self._lock:
            self._advance()
            return self._current()

    @property
    def state(self) -> ChairState:
        """IDLE, MOVING or STOPPED."""
        with self._lock:
            self._advance()
            return self._state

    @property
    def nominal_beam_from_patient(self) -> FloatArray:
        """The pose the chair believes in (from its encoders), 4×4."""
        return beam_from_patient(self.axes, self.geometry)

    @property
    def beam_from_patient(self) -> FloatArray:
        """The TRUE pose of the patient support now (deformation included), 4×4."""
        with self._lock:
            self._advance()
            axes = self._current()
            return (
                self._repeat
                @ self.deformation.perturbation(axes)
                @ beam_from_patient(axes, self.geometry)
            )

    def true_patient_points(self, points_patient_mm: FloatArray) -> FloatArray:
        """Where patient-frame points really are now.

        Parameters
        ----------
        points_patient_mm : (N, 3) array_like
            Points fixed to the patient support (head targets, backrest targets), mm.

        Returns
        -------
        (N, 3) ndarray of float64
            The same points in the beam frame, mm.
        """
        p = as_array(points_patient_mm, (None, 3), "points_patient_mm")
        M = self.beam_from_patient
        return p @ M[:3, :3].T + M[:3, 3]


class SimulatedChair:
    """A :class:`~spg.devices.protocols.Chair` that drives a :class:`ChairModel` directly.

    The same messages as on the wire are exchanged, as objects, so the simulated controller
    applies the same rules (sequence numbers, limits, emergency stop).

    Parameters
    ----------
    model : ChairModel
        The simulated controller.
    sleep : callable, optional
        Waits while a move runs; pass a fake clock's advance function in tests.
    poll_s : float
        Polling interval while waiting for a move.
    move_timeout_s : float
        A move not complete after this long is stopped and reported as a fault.
    """

    def __init__(
        self,
        model: ChairModel,
        *,
        sleep: Callable[[float], None] = time.sleep,
        poll_s: float = 0.01,
        move_timeout_s: float = 600.0,
    ) -> None:
        self.model = model
        self._sleep = sleep
        self._poll_s = poll_s
        self._move_timeout_s = move_timeout_s
        status = model.handle(StatusQuery(0))[-1]
        assert isinstance(status, StatusReport)
        self._next = status.last_seq + 1
        self._closed = False
        # A move's DONE or FAIL that arrives with the reply to a query made meanwhile (another
        # thread reading the position during the move), kept for the move's own wait.
        self._events: list[ChairMessage] = []
        self._events_lock = threading.Lock()

    def _take_seq(self) -> int:
        if self._closed:
            raise DeviceFault("simulated chair: link is closed")
        seq, self._next = self._next, self._next + 1
        return seq

    def _send(self, message: HostMessage) -> ChairMessage:
        replies = self.model.handle(message)
        found = None
        for reply in replies:
            if reply.seq == message.seq and isinstance(
                reply, Ack | Nak | PositionReport | StatusReport
            ):
                found = reply
            elif isinstance(reply, Done | Fail):
                with self._events_lock:
                    self._events.append(reply)
        if found is not None:
            return found
        raise DeviceFault(f"simulated chair: no reply to {message!r}")

    def _run(self, message: Move | Zero, what: str) -> ChairMoveResult:
        reply = self._send(message)
        if isinstance(reply, Nak):
            raise ChairRejected(
                f"chair rejected {what} (seq {message.seq}): {reply.code.value} {reply.detail}",
                reply.code,
            )
        waited = 0.0
        while True:
            with self._events_lock:
                events, self._events = [*self._events, *self.model.poll()], []
            for event in events:
                if isinstance(event, Done) and event.seq == message.seq:
                    return ChairMoveResult(event.seq, event.axes, event.dropped_roll_deg)
                if isinstance(event, Fail) and event.seq == message.seq:
                    raise ChairRejected(
                        f"chair aborted {what} (seq {message.seq}): "
                        f"{event.code.value} {event.detail}; chair is STOPPED, RESET needed",
                        event.code,
                    )
            if waited > self._move_timeout_s:
                self.stop()
                raise DeviceFault(
                    f"chair {what} (seq {message.seq}) not complete after "
                    f"{self._move_timeout_s:.1f} s; emergency stop sent"
                )
            self._sleep(self._poll_s)
            waited += self._poll_s

    def move(self, motion: PatientMotion) -> ChairMoveResult:
        """Move the patient by ``motion`` (beam system): new pose = ``motion ∘ current``."""
        return self._run(move_from_motion(self._take_seq(), motion), "MOVE")

    def move_to_zero(self) -> ChairMoveResult:
        """Drive to the configured zero position."""
        return self._run(Zero(self._take_seq()), "ZERO")

    def position(self) -> ChairAxes:
        """The axis readings."""
        reply = self._send(PositionQuery(self._take_seq()))
        assert isinstance(reply, PositionReport)
        return reply.axes

    def status(self) -> ChairStatus:
        """State and last accepted sequence number."""
        reply = self._send(StatusQuery(self._take_seq()))
        assert isinstance(reply, StatusReport)
        return ChairStatus(reply.state, reply.last_seq)

    def stop(self) -> None:
        """Emergency stop."""
        self.model.handle(Stop(self._next))

    def reset(self) -> None:
        """Clear a latched emergency stop."""
        reply = self._send(Reset(self._take_seq()))
        if isinstance(reply, Nak):
            raise ChairRejected(
                f"chair rejected RESET: {reply.code.value} {reply.detail}", reply.code
            )

    def close(self) -> None:
        """Release the simulated link."""
        self._closed = True

    @property
    def beam_from_patient(self) -> FloatArray:
        """The TRUE pose of the patient support (for simulated cameras), 4×4."""
        return self.model.beam_from_patient

    def true_patient_points(self, points_patient_mm: FloatArray) -> FloatArray:
        """Patient-frame points where the chair really put them, (N, 3) mm."""
        return self.model.true_patient_points(points_patient_mm)
