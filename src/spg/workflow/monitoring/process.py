"""A monitoring run in its own operating-system process (§8.5; docs/CONSOLE.md, "Monitoring in
its own process").

An observer that shares the loop's interpreter — a web server with its WebSocket readers and
image encoding — takes the interpreter's lock from the loop however well it is written: last
session's console measurements showed the loop's p99 frame time 3.75× worse with one browser.
:class:`MonitoringProcess` therefore runs the whole run in a child process that owns, for the
run's length, what the loop needs — the camera rig, the interlock it drives and its own
record-store connection — and decides the permit by itself.  The parent only sends commands and
reads results, both through pipes:

* parent → child: ``stop`` (hold now), ``watch`` (send live images or not) and ``command``
  (anything else the child's run understands: the simulation panel's actions), each answered.
  The child's listener handles ``stop`` and ``watch`` itself and only queues a ``command`` for
  a worker thread, in order: a command that blocks never keeps a ``stop`` waiting in the pipe;
* child → parent: ``ready``, ``frame`` (every decided frame, latest first, with the wall-clock
  times it was captured, decided by the loop and sent), ``permit`` (every change of the
  interlock's state, as the child sees it), ``stream_start`` and ``stream`` (the loop's
  :class:`~spg.workflow.monitoring.publish.FramePublisher` calls, for a live stream the parent
  serves, such as OpenIGTLink), ``reply``, and at the end ``end`` (summary and session) or
  ``failed``;
* child → parent through a pipe of their own: ``preview`` (the latest images, downscaled, at
  most ``preview_hz`` and only while watched), sent by a thread of ordinary priority, off the
  loop's CPUs where the loop has its own.  A permit
  change never waits behind an image: last session the images (about 0.8 MB a message) shared
  the results pipe, and a decided frame queued behind one until the console had read it all.

**Start method: ``forkserver``.**  ``fork`` from a multi-threaded server copies locks that other
threads may hold at that instant (logging, the record store's engine, the uvicorn loop's) into a
child where nobody will ever release them.  ``spawn`` is clean but re-imports SPG in every child
(seconds on a loaded machine, on the path from "Start monitoring" to the beam).  A forkserver
is started once, single-threaded, imports the modules named in ``preload`` and forks each
child from that clean state: no lock is held at the fork, and the child rebuilds everything
else from picklable state (room configuration, session, positioning result, scene state,
database URL), as ``spg monitor`` does.  :func:`warm_up` starts the server ahead of time.

**Safety.**  The child sends nothing from the loop's thread: the loop's ``publish`` hook stores
the frame and wakes the child's reporter thread, which does the sending at once, so a parent
that stops reading can stall only that thread (and the images' thread).  The parent closing
the pipe (its process died, or :meth:`MonitoringProcess.close`) makes the child drop the permit
at once and end the run (``operator stop``).  The child dying ends its relay heartbeat, so
the interlock's watchdog opens the permit; the parent sees the pipe close without an ``end``
and reports ``died`` with the exit code.  ``stop`` sets the loop's stop flag (it ends before
its next grab) and, should the loop not have ended ``stop_grace_s`` later, drops the permit from
a timer the listener starts.
"""

from __future__ import annotations

import contextlib
import itertools
import multiprocessing
import multiprocessing.connection
import multiprocessing.forkserver
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from spg.devices.ordinary import become_ordinary, thread_scheduling
from spg.devices.protocols import Frame, Interlock, PermitState
from spg.errors import DeviceFault, SPGError, describe_exception
from spg.workflow.monitoring.preview import Preview
from spg.workflow.monitoring.publish import FramePublisher
from spg.workflow.monitoring.types import FramePublication, Publisher

__all__ = [
    "START_METHOD",
    "ChildRun",
    "MonitoringProcess",
    "Preview",
    "RunBody",
    "warm_up",
]

#: How monitoring processes are started (see the module notes).
START_METHOD = "forkserver"

Message = tuple[Any, ...]


#: The run itself, called in the child's main thread with the loop's ``stop`` flag, its
#: ``publish`` hook and a frame publisher (None unless streaming); returns ``(summary, session)``
#: (:func:`~spg.workflow.monitoring.stage.monitor_positioned` and the context's new session).
RunBody = Callable[[Callable[[], bool], Publisher, FramePublisher | None], tuple[Any, Any]]


@dataclass
class ChildRun:
    """What the child's ``build`` returns: a run ready to start, on devices it owns.

    Attributes
    ----------
    interlock : Interlock
        The permit the run drives (opened in the child, closed here at the run's end).
    run : RunBody
        The monitoring run (on the child's rig and its own record-store connection).
    latest : callable
        The rig's latest grab as ``(frames, arrived_s)`` (wall-clock s) or None.
    command : callable
        ``(name, args) -> text``: the other commands the run understands; raises
        :class:`~spg.errors.SPGError` for one it refuses.
    close : callable
        Releases the devices and the records (after the interlock is closed).
    """

    interlock: Interlock
    run: RunBody
    latest: Callable[[], tuple[Sequence[Frame], float] | None]
    command: Callable[[str, dict[str, Any]], str]
    close: Callable[[], None]


def _context(preload: Sequence[str]) -> Any:
    ctx = multiprocessing.get_context(START_METHOD)
    ctx.set_forkserver_preload(list(preload))
    return ctx


def warm_up(preload: Sequence[str]) -> None:
    """Start the forkserver now, importing ``preload`` (module names) once for every child."""
    _context(preload)
    multiprocessing.forkserver.ensure_running()


class MonitoringProcess:
    """The parent's handle on a monitoring run in its own process (see the module notes).

    Parameters
    ----------
    build : callable
        A module-level function (picklable by reference) run in the child with ``spec``; it
        opens the devices and returns a :class:`ChildRun`.
    spec : object
        Picklable: everything the child rebuilds the run from.
    on_message : callable
        Called on the parent's reader thread with every message (a tuple whose first item is
        its kind), and finally with ``("died", exitcode)`` when the child ended without
        ``end`` or ``failed``, then ``("closed", exitcode)``.
    preload : sequence of str
        Modules the forkserver imports once (the ``build`` function's module at least).
    preview_width : int
        Width of the live view's images, pixels.
    preview_hz : float
    stop_grace_s : float
        After ``stop``, how long the child's loop has to end before the child drops the permit.
    stream : bool
        Forward the loop's frame-publisher calls (``stream_start``, ``stream`` messages).
    """

    def __init__(
        self,
        build: Callable[[Any], ChildRun],
        spec: Any,
        on_message: Callable[[Message], None],
        *,
        preload: Sequence[str] = (),
        preview_width: int = 512,
        preview_hz: float = 10.0,
        stop_grace_s: float = 0.25,
        stream: bool = False,
    ) -> None:
        mp = _context(preload)
        self._on_message = on_message
        cmd_r, self._cmd = mp.Pipe(duplex=False)
        self._res, res_w = mp.Pipe(duplex=False)
        self._bulk, bulk_w = mp.Pipe(duplex=False)  # the live images: never ahead of a permit
        self._send_lock = threading.Lock()
        self._replies: dict[int, tuple[threading.Event, list[Any]]] = {}
        self._ids = itertools.count(1)
        self.process = mp.Process(
            target=_child_main,
            args=(
                build,
                spec,
                cmd_r,
                res_w,
                bulk_w,
                preview_width,
                preview_hz,
                stop_grace_s,
                stream,
            ),
            name="spg-monitoring-run",
            daemon=True,
        )
        self.process.start()
        cmd_r.close()
        res_w.close()
        bulk_w.close()
        self.ended = threading.Event()
        """Set once the child's pipe closed and every message was handled."""
        self._reader = threading.Thread(
            target=self._read, name="spg-monitoring-reader", daemon=True
        )
        self._reader.start()
        self._bulk_reader = threading.Thread(
            target=self._read_bulk, name="spg-monitoring-images", daemon=True
        )
        self._bulk_reader.start()

    # ------------------------------------------------------------------ parent → child
    def _send(self, message: Message) -> bool:
        with self._send_lock:
            try:
                self._cmd.send(message)
            except (OSError, ValueError):  # the child is gone (or the pipe closed)
                return False
        return True

    def stop(self, why: str) -> bool:
        """Hold the beam: the loop ends before its next grab (False: the child is gone)."""
        return self._send(("stop", why))

    def watch(self, on: bool) -> None:
        """Send live images (while a page shows camera images) or not."""
        self._send(("watch", bool(on)))

    def command(self, name: str, args: dict[str, Any], timeout_s: float = 5.0) -> str:
        """Run one of the child's commands and return its text.

        Raises
        ------
        SPGError
            The child's refusal, with its message.
        DeviceFault
            The run has ended, or gave no answer within ``timeout_s``.
        """
        key = next(self._ids)
        done = threading.Event()
        box: list[Any] = []
        self._replies[key] = (done, box)
        try:
            if not self._send(("command", key, name, args)) or not done.wait(timeout_s):
                raise DeviceFault(f"the monitoring process did not answer {name!r}")
        finally:
            self._replies.pop(key, None)
        ok, text = box
        if not ok:
            raise SPGError(text)
        return str(text)

    def kill(self) -> None:
        """End the child at once (SIGKILL): its relay heartbeat stops, the watchdog opens."""
        with contextlib.suppress(Exception):
            self.process.kill()

    def close(self) -> None:
        """Close the command pipe (the child holds and ends), then wait for it."""
        with self._send_lock:
            self._cmd.close()
        self.join(5.0)
        if self.process.is_alive():
            self.kill()
            self.join(2.0)

    def join(self, timeout: float | None = None) -> bool:
        """Wait for the run to end and its messages to be handled; True when it has."""
        return self.ended.wait(timeout)

    @property
    def alive(self) -> bool:
        """Whether the run has not ended yet."""
        return not self.ended.is_set()

    # ------------------------------------------------------------------ child → parent
    def _read(self) -> None:
        finished = False
        try:
            while True:
                try:
                    message = self._res.recv()
                except (EOFError, OSError):  # the child's end closed the pipe
                    break
                except Exception:  # a message that cannot be read: nobody reads the run now
                    self.process.kill()
                    break
                kind = message[0]
                if kind == "reply":
                    waiting = self._replies.get(message[1])
                    if waiting is not None:
                        waiting[1].extend(message[2:])
                        waiting[0].set()
                    continue
                if kind in ("end", "failed"):
                    finished = True
                self._deliver(message)
        finally:
            self._res.close()
            self.process.join(5.0)
            if self.process.is_alive():
                # The results stopped for another reason than the child's end (an unreadable
                # message, a handler that raised): a child nobody reads may still hold the
                # permit, so it is ended before "closed" lets its devices be reopened.
                self.process.kill()
                self.process.join(5.0)
            code = self.process.exitcode
            if not finished:
                self._deliver(("died", code))
            self._deliver(("closed", code))
            for done, box in list(self._replies.values()):
                box.extend([False, "the monitoring run has ended"])
                done.set()
            self.ended.set()

    def _read_bulk(self) -> None:
        try:
            while not self.ended.is_set():
                try:
                    message = self._bulk.recv()
                except (EOFError, OSError):
                    return
                self._deliver(message)
        finally:
            self._bulk.close()

    def _deliver(self, message: Message) -> None:
        with contextlib.suppress(Exception):  # an observer's bug must not stop the reader
            self._on_message(message)


# ---------------------------------------------------------------------- the child
class _Out:
    """The child's result pipe: one sender at a time; a closed parent makes it mute."""

    def __init__(self, conn: multiprocessing.connection.Connection) -> None:
        self.conn = conn
        self.lock = threading.Lock()
        self.broken = False

    def send(self, message: Message) -> None:
        if self.broken:
            return
        with self.lock:
            try:
                self.conn.send(message)
            except (OSError, ValueError):
                self.broken = True


def _previews(latest: tuple[Sequence[Frame], float] | None, width: int) -> Message | None:
    if latest is None:
        return None
    frames, arrived = latest
    return ("preview", tuple(Preview.of(f, width) for f in frames), arrived)


class _Forward:
    """A :class:`~spg.workflow.monitoring.publish.FramePublisher` that queues the loop's calls
    for the reporter thread (never blocks, drops the oldest when full).
    """

    def __init__(self, wake: threading.Event) -> None:
        self.queue: deque[Message] = deque(maxlen=64)
        self.wake = wake

    def start(self, target_ids: Sequence[str], targets_beam_mm: Any) -> None:
        self.queue.append(("stream_start", tuple(target_ids), np.array(targets_beam_mm)))
        self.wake.set()

    def publish(self, timestamp_s: float, displacements_mm: Any, permit_on: bool) -> None:
        d = None if displacements_mm is None else np.array(displacements_mm)
        self.queue.append(("stream", timestamp_s, d, permit_on))
        self.wake.set()


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt  # SIGTERM: the runner stops the loop and drops the permit


def _child_main(
    build: Callable[[Any], ChildRun],
    spec: Any,
    commands: multiprocessing.connection.Connection,
    results: multiprocessing.connection.Connection,
    images: multiprocessing.connection.Connection,
    preview_width: int,
    preview_hz: float,
    stop_grace_s: float,
    stream: bool,
) -> None:
    """The monitoring process (see the module notes)."""
    signal.signal(signal.SIGTERM, _interrupt)
    # OpenCV on the calling thread only, in this whole process: its worker pool runs at the
    # ordinary policy on any CPU, so a real-time loop calling OpenCV would wait on threads that
    # the browsers' work delays, and the live view's resize would spread onto the loop's CPU.
    cv2.setNumThreads(0)
    home = thread_scheduling()  # the process's own, before the run raises its threads
    out = _Out(results)
    bulk = _Out(images)
    try:
        run = build(spec)
    except SPGError as exc:
        out.send(("failed", "refused", str(exc)))
        return
    except Exception as exc:
        out.send(("failed", "error", describe_exception(exc)))
        return
    stop = threading.Event()
    finished = threading.Event()
    wake = threading.Event()
    watching = threading.Event()
    decided = threading.Event()  # a frame was just decided: the loop now waits for its grab
    box: list[tuple[FramePublication, float, float] | None] = [None]
    forward = _Forward(wake) if stream else None

    def arrival() -> float:
        latest = run.latest()
        return time.time() if latest is None else latest[1]

    def publish(frame: FramePublication) -> None:
        # The loop's thread, after the frame's permit action: store and wake, nothing else.
        box[0] = (frame, arrival(), time.time())
        wake.set()
        decided.set()
        if not images_started:
            images_started.append(True)
            loop_cpus[0] = thread_scheduling().cpus
            threading.Thread(target=send_images, name="spg-monitoring-images", daemon=True).start()

    def drop(why: str) -> None:
        with contextlib.suppress(Exception):
            if run.interlock.state is PermitState.ON:
                run.interlock.drop(why)

    # The run's other commands (the simulation panel's, a camera's gain) wait here for the
    # command worker: the listener never runs one, so a command that blocks (a camera that
    # takes seconds to set its gain) cannot keep a Stop behind it in the pipe.
    pending: deque[tuple[Any, str, dict[str, Any]]] = deque()
    queued = threading.Condition()

    def listen() -> None:
        # Reads the pipe and nothing else: a Stop sets the loop's flag (and the permit drop's
        # timer) the moment it arrives, whatever command is queued or running.
        while True:
            try:
                message = commands.recv()
            except (EOFError, OSError):
                # The console is gone: nobody can press Stop any more.  Hold, then end.
                stop.set()
                drop("the console process is gone: nobody can press Stop")
                out.send(("log", "the console's pipe closed: beam held, monitoring ends"))
                return
            kind = message[0]
            if kind == "stop":
                stop.set()
                timer = threading.Timer(stop_grace_s, drop, args=(f"console: {message[1]}",))
                timer.daemon = True
                timer.start()
            elif kind == "watch":
                (watching.set if message[1] else watching.clear)()
            elif kind == "command":
                with queued:
                    if not workers:
                        worker = threading.Thread(
                            target=work, name="spg-monitoring-run-commands", daemon=True
                        )
                        worker.start()
                        workers.append(worker)
                    pending.append(message[1:])
                    queued.notify()

    workers: list[threading.Thread] = []

    def work() -> None:
        # The commands in the order they came, off the listener's thread and at the process's
        # own scheduling (the ordinary policy, its nice value and all its CPUs, not the loop's
        # pinned one), set again before each (the thread inherits the listener's real-time
        # policy, and the loop's start gives it to every thread alive then): a simulation
        # command never competes with the loop for the processor.
        while True:
            with queued:
                while not pending:
                    queued.wait()
                key, name, args = pending.popleft()
            become_ordinary(home, avoid=loop_cpus[0])
            try:
                out.send(("reply", key, True, run.command(name, args)))
            except SPGError as exc:
                out.send(("reply", key, False, str(exc)))
            except Exception as exc:
                out.send(("reply", key, False, describe_exception(exc)))

    def report() -> None:
        # Small messages only (the permit, the decided frames, the stream), each sent as soon
        # as the loop publishes it: the images go through their own pipe (send_images).
        last_frame: object = None
        last_state: PermitState | None = None
        while True:
            over = finished.is_set()  # one last pass after the run's end
            wake.wait(0.01)
            wake.clear()
            state = run.interlock.state
            if state is not last_state:
                last_state = state
                out.send(("permit", state.value, time.time()))
            latest = box[0]
            if latest is not None and latest is not last_frame:
                last_frame = latest
                frame, arrived, decided = latest
                out.send(("frame", frame, arrived, decided, time.time()))
            while forward is not None and forward.queue:
                out.send(forward.queue.popleft())
            if over:
                return

    images_started: list[bool] = []
    # The loop's CPUs, read on the loop's thread at its first frame: the image thread and the
    # command worker keep off them (where the loop is pinned to some of the process's).
    loop_cpus: list[frozenset[int] | None] = [None]

    def send_images() -> None:
        # Started from the loop's thread once it runs, so the run's real-time scheduling (given
        # to the threads alive at its start) is not this thread's, but it inherits the loop
        # thread's: it gives itself back the process's own (the ordinary policy, its nice value
        # and all its CPUs, not the loop's pinned one), and the live images wait for the
        # processor behind the loop, the permit's messages and the console, never ahead of them.
        # Each image is taken just after the loop decided a frame, while the loop waits for its
        # next grab (a camera's exposure, the simulator's render): what little of the
        # downscaling and pickling holds the interpreter's lock then delays no frame's
        # processing.
        become_ordinary(home, avoid=loop_cpus[0])  # off the loop's CPUs, where it has its own
        period = 1.0 / preview_hz
        next_at = time.monotonic()
        while not finished.is_set() and not bulk.broken:
            if watching.is_set():
                decided.clear()
                decided.wait(period)
                with contextlib.suppress(Exception):  # the live view must never stop the run
                    message = _previews(run.latest(), preview_width)
                    if message is not None:
                        bulk.send(message)
            next_at = max(next_at + period, time.monotonic())
            finished.wait(max(0.0, next_at - time.monotonic()))

    threading.Thread(target=listen, name="spg-monitoring-commands", daemon=True).start()
    reporter = threading.Thread(target=report, name="spg-monitoring-reporter", daemon=True)
    reporter.start()
    out.send(("ready", multiprocessing.current_process().pid))
    try:
        summary, session = run.run(stop.is_set, publish, forward)
        final: Message = ("end", summary, session)
    except SPGError as exc:
        final = ("failed", "refused", str(exc))
    except BaseException as exc:  # the loop dropped the permit on its way out; say why
        final = ("failed", "error", describe_exception(exc))
    finally:
        drop("the monitoring run ended")
        try:
            run.interlock.close()
        finally:
            finished.set()
            wake.set()
            reporter.join(1.0)
            with contextlib.suppress(Exception):
                run.close()
    out.send(("permit", run.interlock.state.value, time.time()))
    out.send(final)
    with contextlib.suppress(Exception):
        results.close()
    with contextlib.suppress(Exception):
        images.close()
