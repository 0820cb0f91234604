"""The console's composition: the room, the records, the users, the stages, monitoring and the
live view, put together once per ``spg console`` (docs/CONSOLE.md).

:class:`ConsoleServer` owns everything the HTTP routes (:mod:`spg.console.app`) act on.  Stage
clicks run on the request's worker thread while holding the rig's owner lock, so a stage, the
live view and a monitoring run never grab at the same time.  A monitoring run is a process of
its own (:mod:`spg.console.monitor_child`); the forkserver it is forked from is started with
the console, so "Start monitoring" does not wait for SPG's imports.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import secrets
import threading
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from spg.assembly.rooms import OpenRoom, open_room
from spg.config import IGTLConfig, RoomConfig
from spg.console import records
from spg.console.handover import RoomHandover
from spg.console.live import CameraView, LiveView
from spg.console.monitor_child import PRELOAD, RunSpec, build_run, loop_realtime
from spg.console.qa import ConsoleQA
from spg.console.rig import ConsoleRig, Occluder
from spg.console.service import ConsoleStages
from spg.console.treatment import DisconnectPolicy, Treatment
from spg.console.users import Permission, Role, UserDirectory, Viewer
from spg.devices.igtl import IGTLServer, MonitoringStream
from spg.devices.protocols import Frame
from spg.errors import InputError, SPGError, StageRefused, describe_exception
from spg.formats.plan import read_plan
from spg.room.elements import DistractorKind
from spg.sim.camera_faults import CameraFaultKind
from spg.sim.patient_motion import PatientMotionModel, SuddenMovement
from spg.sim.room import SimulatedRoom
from spg.store import RecordStore
from spg.workflow.locks import stage_locks
from spg.workflow.monitoring.preview import Preview
from spg.workflow.monitoring.process import MonitoringProcess, warm_up
from spg.workflow.monitoring.run import MonitoringSettings
from spg.workflow.monitoring.stage import room_frame_interval_s
from spg.workflow.positioning import PositioningResult
from spg.workflow.qa_gate import require_daily_qa
from spg.workflow.session import Stage

__all__ = ["ConsoleServer", "ConsoleSettings", "Refused"]


class Refused(Exception):
    """A request the console refuses (HTTP ``status``) with a message for the operator."""

    def __init__(self, message: str, status: int = 403) -> None:
        super().__init__(message)
        self.status = status


@dataclass(frozen=True)
class ConsoleSettings:
    """How the console runs.

    Parameters
    ----------
    database : pathlib.Path or str
        The records database: an SQLite file or a database URL.
    calibration_dir : Path
        The stations' parameter files.
    plan_files : tuple of Path
        Plans offered besides the simulated room's patient.
    seed : int
        Seed of the simulated room.
    session_ttl_s : float
        How long a login lasts.
    on_disconnect : DisconnectPolicy
        What losing every console connection while the beam is on does (default hold).
    disconnect_grace_s : float
        How long a reload may take before that happens, s.
    beam_on_s : float
        The dose: seconds of beam per monitoring run.
    sway_mm : float
        The simulated patient's breathing sway, mm.
    live_rate_hz : float
        Live-view rate, messages (every camera's image) a second: 12 by default, so that a page
        gets at least the issue's 10 a second with the jitter of a loaded machine (9.9 measured
        at 10; docs/BENCHMARKS.md, "Operator console", run 7).
    igtl : IGTLConfig or None
        Serve OpenIGTLink while monitoring on this port and interface (``room.toml``'s
        ``[igtl]``, as ``spg monitor --igtl``); None (the default) is off.
    """

    database: Path | str
    calibration_dir: Path
    plan_files: tuple[Path, ...] = ()
    seed: int = 0
    session_ttl_s: float = 8 * 3600.0
    on_disconnect: DisconnectPolicy = DisconnectPolicy.HOLD
    disconnect_grace_s: float = 1.0
    beam_on_s: float = 600.0
    sway_mm: float = 0.2
    live_rate_hz: float = 12.0
    igtl: IGTLConfig | None = None


class ConsoleServer:
    """Everything behind the console's routes (see the module notes).

    Parameters
    ----------
    config : RoomConfig
    settings : ConsoleSettings
    room : OpenRoom, optional
        An open room (default: :func:`~spg.workflow.rooms.open_room` of ``config``).
    clock : callable, optional
        Wall-clock UTC time for logins (tests move it to expire one).
    """

    def __init__(
        self,
        config: RoomConfig,
        settings: ConsoleSettings,
        *,
        room: OpenRoom | None = None,
        clock: Callable[[], dt.datetime] | None = None,
    ) -> None:
        self.config = config
        self.settings = settings
        plans = {}
        for path in settings.plan_files:
            plan = read_plan(path)
            plans[plan.patient] = plan
        self.room = room if room is not None else open_room(config, seed=settings.seed)
        self.sim = self.room if isinstance(self.room, SimulatedRoom) else None
        if self.sim is not None:
            plans.setdefault(self.sim.plan.patient, self.sim.plan)
        try:
            self.store = RecordStore.open(settings.database)
        except BaseException:
            self.room.close()
            raise
        notes = self._reconcile()
        self.ctx = self.room.context(self.store, settings.calibration_dir, operator="console")
        self.rig = ConsoleRig(self.ctx.rig, simulated=self.sim is not None)
        self.ctx.rig = self.rig
        self.stages = ConsoleStages(self.ctx, plans)
        self.qa = ConsoleQA(self.ctx, self.stages.chair.inner, self.room.qa_environment, config.qa)
        self.treatment = Treatment(
            self.ctx,
            self.rig.owner,
            self.store,
            self._launch,
            on_disconnect=settings.on_disconnect,
            disconnect_grace_s=settings.disconnect_grace_s,
            reconcile=self._reconcile,
        )
        self.handover = RoomHandover(self)
        for note in notes:
            self.treatment.log(note)
        # The monitoring processes' forkserver, started now (its imports take seconds).
        self._warm = threading.Thread(target=warm_up, args=(PRELOAD,), daemon=True)
        self._warm.start()
        kwargs: dict[str, Any] = {} if clock is None else {"clock": clock}
        self.users = UserDirectory(self.store, session_ttl_s=settings.session_ttl_s, **kwargs)
        self.setup_token: str | None = None if self.users.has_users() else secrets.token_urlsafe(16)
        self.thresholds: dict[str, int] = {}
        self.live = LiveView(
            grab=self._live_grab,
            latest=self._latest,
            views=self._camera_view,
            watching=lambda: self.treatment.viewers > 0,
            searching=lambda: not self.treatment.running,
            size_px=self.ctx.settings.target_size_px,
            rate_hz=settings.live_rate_hz,
            controls=self._controls,
        )
        self.treatment.on_preview = self.live.wake.set
        self.igtl: IGTLServer | None = None
        if settings.igtl is not None:
            try:
                self.igtl = IGTLServer(settings.igtl.port, settings.igtl.host)
            except BaseException:  # the port is taken: release what is already open
                self.live.close()
                self.room.close()
                self.store.close()
                raise
        self.live.start()
        self._closed = False

    # ------------------------------------------------------------------ life
    def _reconcile(self) -> list[str]:
        """The records as every ``spg`` stage leaves them at its start: a monitoring run left
        open by a console (and its monitoring process) that ended abnormally is closed as ended
        abnormally, with the permit recorded off (:meth:`~spg.store.RecordStore.recover`) —
        while holding the room's locks, so a live ``spg`` session's run is never closed.
        """
        try:
            with stage_locks(self.config, self.settings.database):
                return list(self.store.recover().notes)
        except SPGError as exc:  # a live session holds the room: its runs are not unfinished
            return [f"the records were not reconciled at the console's start: {exc}"]

    def close(self) -> None:
        """Hold any beam, stop the threads, release the devices and the records.

        A room handed to a running monitoring process is not opened again when the process
        ends (:meth:`~spg.console.handover.RoomHandover.close`): its devices stay closed for
        the next program (or console) to open.
        """
        if self._closed:
            return
        self._closed = True
        self.handover.close()
        self.treatment.close()
        self.stages.chair.release()
        self.live.close()
        if self.igtl is not None:
            self.igtl.close()
        try:
            if not self.handover.released:  # else the last monitoring process closed them
                self.room.close()
        finally:
            self.store.close()

    # ------------------------------------------------------------------ authorisation
    def require(self, viewer: Viewer, permission: Permission, what: str) -> None:
        """Refuse (403, audited) unless ``viewer`` may ``what``."""
        if not viewer.can(permission):
            self.audit(
                viewer, "console: request refused", {"what": what, "role": viewer.role.value}
            )
            raise Refused(
                f"{what} needs the {permission.value} permission; {viewer.role.value}s lack it"
            )

    def audit(
        self, viewer: Viewer | str, action: str, detail: dict[str, Any] | None = None
    ) -> None:
        """Record an action of ``viewer`` in the audited records."""
        name = viewer if isinstance(viewer, str) else viewer.name
        self.store.record_operator_action(operator=name, action=action, detail=detail or {})

    def create_first_admin(self, token: str, name: str, password: str) -> None:
        """Create the first admin with the one-time setup token printed at start."""
        if self.setup_token is None or self.users.has_users():
            raise Refused("the console already has users: log in", 409)
        if not secrets.compare_digest(token, self.setup_token):
            self.audit(name or "?", "console: failed setup", {"reason": "wrong setup token"})
            raise Refused("wrong setup token", 403)
        self.users.add_user(name, Role.ADMIN, password, by="setup token")
        self.setup_token = None
        self.audit(name, "console: first admin created", {})

    # ------------------------------------------------------------------ stages
    def run_stage(
        self,
        viewer: Viewer,
        action: str,
        step: Callable[[], Any],
        detail: dict[str, Any] | None = None,
        *,
        needs: Stage | None = None,
    ) -> Any:
        """Run one stage step as ``viewer`` with the rig owned; audit it with its outcome.

        ``needs`` is checked against the session first, so a stage out of order is refused at
        once (with the workflow's message) rather than after waiting for the cameras.
        """
        self.require(viewer, Permission.OPERATE, action)
        if self.treatment.running:
            raise StageRefused("monitoring is running: press Stop first")
        self.qa.refresh()  # the daily-QA banner at the start of every stage, as spg shows it
        if needs is not None:
            try:
                self.ctx.session.require(needs)
            except StageRefused as exc:
                self.audit(viewer, f"{action}: refused", {"reason": str(exc), **(detail or {})})
                raise
        if not self.rig.owner.acquire(timeout=30.0):
            raise StageRefused("the cameras are busy with another stage")
        try:
            self.handover.require()  # the devices back from the last monitoring process
            self.ctx.operator = viewer.name
            try:
                result = step()
            except StageRefused as exc:
                self.audit(viewer, f"{action}: refused", {"reason": str(exc), **(detail or {})})
                raise
            self.audit(viewer, action, detail)
            return result
        finally:
            self.rig.owner.release()

    def start_monitoring(self, viewer: Viewer) -> None:
        """Start monitoring after the positioning of this console."""
        self.require(viewer, Permission.OPERATE, "monitoring")
        positioned = self.stages.positioned
        if positioned is not None and not positioned.aligned:
            positioned = None
        interval = room_frame_interval_s(self.room)
        settings = MonitoringSettings(
            tolerance_mm=self.config.tolerances.monitoring_mm,
            beam_on_s=self.settings.beam_on_s,
            frame_interval_s=interval,
            realtime=loop_realtime(self.config.monitoring),
        )
        self.ctx.operator = viewer.name
        try:
            require_daily_qa(self.ctx, "monitoring")
            self.treatment.start(positioned, settings, viewer.name, stream=self._igtl_stream)
        except StageRefused as exc:
            self.audit(viewer, "monitoring: refused", {"reason": str(exc)})
            raise

    def _launch(
        self,
        positioned: PositioningResult,
        settings: MonitoringSettings,
        reason: str,
        on_message: Callable[[tuple[Any, ...]], None],
        stream: bool,
    ) -> MonitoringProcess:
        """The run's process, given the room and the scene as this console left them.

        In a room with devices of its own the console's room is closed first and opened again
        when the process has ended (:class:`~spg.console.handover.RoomHandover`).
        """
        if self.store.key_path is None:
            raise StageRefused(
                "monitoring runs in its own process with its own connection to the records; an "
                "in-memory database cannot be shared with it: give --db a file or a database URL"
            )
        sim = self.sim
        controls = {
            camera: {c.name: c.value for c in self.rig.controls(camera)}
            for camera in self.ctx.camera_names
        }
        spec = RunSpec(
            config=self.config,
            seed=self.settings.seed,
            database=str(self.settings.database),
            calibration_dir=self.settings.calibration_dir,
            operator=self.ctx.operator,
            session=self.ctx.session,
            positioned=positioned,
            settings=settings,
            permit_reason=reason,
            thresholds=dict(self.ctx.thresholds),
            chair=None if sim is None else sim.state(None),
            contents=None if sim is None else sim.cameras.contents,
            motion=None if sim is None else PatientMotionModel.breathing(self.settings.sway_mm),
            occluders=self.rig.occluders,
            controls={k: v for k, v in controls.items() if v},
        )
        handover = self.handover

        def relay(message: tuple[Any, ...]) -> None:
            if message[0] == "closed" and handover.released and handover.closed:
                self.treatment.log(
                    "the monitoring process ended while the console closes: the room's devices "
                    "stay closed"
                )
            elif message[0] == "closed" and handover.released:
                # The process has ended and closed its devices: take them back before the
                # owner lock is released (Treatment's "closed"), so no stage grabs in between.
                try:
                    handover.reopen()
                except Exception as exc:
                    self.treatment.log(
                        "the room's devices could not be opened again after monitoring "
                        f"({describe_exception(exc)}); the next stage tries again"
                    )
                else:
                    self.treatment.log(
                        "the monitoring process ended: the console took the room's devices back"
                    )
            on_message(message)

        try:
            if handover.needed:
                handover.release()
                self.treatment.log(
                    "the room's devices (chair, relay, cameras) were closed here and handed to "
                    "the monitoring process"
                )
            return MonitoringProcess(
                build_run,
                spec,
                relay,
                preload=PRELOAD,
                preview_width=self.live.width,
                preview_hz=self.settings.live_rate_hz,
                stop_grace_s=self.treatment.stop_grace_s,
                stream=stream,
            )
        except BaseException:
            if handover.released:
                with contextlib.suppress(SPGError):  # else the next stage tries again
                    handover.reopen()
            raise

    def _igtl_stream(self, positioned: PositioningResult) -> MonitoringStream | None:
        """The run's OpenIGTLink stream (as ``spg monitor --igtl``), or None when it is off."""
        last = positioned.last
        if self.igtl is None or last is None:
            return None
        return MonitoringStream(
            self.igtl,
            beam_from_scan=last.transform.transform.as_matrix(),
            tumour_scan_mm=positioned.plan.tumour_scan,
        )

    # ------------------------------------------------------------------ QA
    def run_qa(self, viewer: Viewer, frequency: str, tests: list[str]) -> dict[str, Any]:
        """A QA run by a physicist (``spg qa daily|monthly|annual``), with the rig owned."""
        self.require(viewer, Permission.QA, "QA")
        run = self.run_stage(
            viewer,
            f"qa: {frequency} run",
            lambda: self.qa.run(frequency, tests, viewer.name),
            {"frequency": frequency, "tests": tests},
        )
        self.treatment.log(
            f"{frequency} QA run {run.run_id} by {viewer.name}: "
            + ("passed" if run.passed else "FAILED (" + ", ".join(run.failed) + ")")
        )
        return dict(run.to_json())

    def acknowledge_qa(self, viewer: Viewer, run_id: int, reason: str) -> int:
        """A physicist acknowledges failed QA run ``run_id`` with ``reason`` (audited)."""
        self.require(viewer, Permission.QA, "acknowledging a QA run")
        return self.qa.acknowledge(run_id, reason, viewer.name)

    # ------------------------------------------------------------------ live view
    def _live_grab(self) -> None:
        if self.treatment.running or self.handover.released:
            return
        if self.rig.owner.acquire(blocking=False):
            try:
                self.rig.grab()
            finally:
                self.rig.owner.release()

    def _latest(self) -> tuple[tuple[Frame | Preview, ...], float] | None:
        if self.treatment.running:  # the monitoring process's images, downscaled there
            _, previews = self.treatment.previews.get()
            if previews is None:
                return None
            shown, arrived = previews
            return tuple(shown), arrived
        g = self.rig.latest
        if g is None:
            return None
        return tuple(g.frames), g.arrived_s

    def _camera_view(self, camera: str) -> CameraView:
        threshold = self.thresholds.get(camera, self.ctx.threshold(camera))
        found: list[list[Any]] = []
        expected: list[list[Any]] = []
        windows: list[list[float]] = []
        st = self.stages
        if camera in st.captures:
            ident = st.edited[camera]
            names = ident.names()
            px = st.captures[camera].capture.pixel
            found = [
                [
                    float(x),
                    float(y),
                    names.get(k),
                    "eliminated"
                    if k in ident.eliminated
                    else ("named" if k in names else "distractor"),
                ]
                for k, (x, y) in enumerate(px)
            ]
            pred = st.captures[camera].preview.prediction
            expected = [
                [float(x), float(y), i] for i, (x, y) in zip(pred.ids, pred.pixel, strict=True)
            ]
        positioned = st.positioned
        if positioned is not None and positioned.aligned and camera in positioned.cameras:
            c = list(positioned.cameras).index(camera)
            half = 12.0
            for i, (x, y) in zip(positioned.reference_ids, positioned.image_px[c], strict=True):
                if np.isfinite(x):
                    expected.append([float(x), float(y), i])
                    if self.treatment.running:
                        windows.append([float(x) - half, float(y) - half, 2 * half, 2 * half])
        return CameraView(threshold, found, expected, windows)

    def _controls(self, camera: str) -> list[dict[str, Any]]:
        return [asdict(c) for c in self.rig.controls(camera)]

    def set_camera_control(
        self, viewer: Viewer, camera: str, name: str, value: float
    ) -> dict[str, Any]:
        """Set a camera's gain or offset where the camera supports it; audited.

        During a monitoring run the control is set where the cameras are: in the run's process
        (which holds them in a room with devices of its own, and is the one whose images count
        in the simulated room too); a room handed over keeps the value for when its devices
        come back (:meth:`~spg.console.handover.RoomHandover.keep_control`).
        """
        self.require(viewer, Permission.OPERATE, "camera controls")
        self.ctx.slot(name=camera)
        args = {"camera": camera, "name": name, "value": float(value)}

        def send() -> bool:
            try:
                return self.treatment.command("control", args)
            except SPGError:
                if self.treatment.running:
                    raise
                return False  # the run ended meanwhile: the room's devices are back here

        if self.rig.handed_over:
            control = self.handover.keep_control(camera, name, value, send)
        else:
            control = self.rig.set_control(camera, name, value)
            send()
        self.audit(
            viewer,
            "live view: camera control set",
            {"camera": camera, "name": name, "value": control.value},
        )
        return asdict(control)

    def set_threshold(self, viewer: Viewer, camera: str, threshold: int | None) -> None:
        """The operator's threshold of the live view's binary image (§4.2.3)."""
        self.require(viewer, Permission.OPERATE, "threshold")
        self.ctx.slot(name=camera)
        if threshold is None:
            self.thresholds.pop(camera, None)
        elif not 1 <= threshold <= 255:
            raise InputError(f"a threshold is 1-255, got {threshold}", field="threshold")
        else:
            self.thresholds[camera] = int(threshold)
            self.ctx.thresholds[camera] = int(threshold)
        self.audit(viewer, "live view: threshold set", {"camera": camera, "threshold": threshold})

    # ------------------------------------------------------------------ simulation panel
    def simulate(
        self, viewer: Viewer, action: str, camera: str | None, amount: float | None
    ) -> str:
        """One action of the simulation panel (physicist, simulated room only)."""
        self.require(viewer, Permission.SIMULATE, "the simulation panel")
        sim = self.sim
        if sim is None:
            raise Refused("the simulation panel exists only in the simulated room", 409)
        cams = self.ctx.camera_names
        cam = camera or cams[0]
        if cam not in cams:
            raise InputError(f"no camera {cam!r}; cameras: {', '.join(cams)}", field="camera")
        if action == "move_patient":
            mm = 4.0 if amount is None else float(amount)
            rng = np.random.default_rng([self.settings.seed, 29])
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            motion = PatientMotionModel.breathing(self.settings.sway_mm).with_sudden(
                SuddenMovement(at_s=0.0, translation_mm=mm * direction, duration_s=0.02)
            )
            if not self.treatment.command("motion", {"motion": motion}):
                sim.cameras.set_motion(motion)
            text = f"patient moved by {mm:g} mm"
        elif action == "occlude":
            positioned = self.stages.positioned
            if positioned is None or cam not in positioned.cameras:
                raise StageRefused("occlusion needs a positioned patient: position first")
            c = list(positioned.cameras).index(cam)
            px = positioned.image_px[c]
            k = next((k for k in range(len(px)) if np.isfinite(px[k, 0])), None)
            if k is None:
                raise StageRefused(f"camera {cam} sees no reference target")
            self.rig.occluders = (
                *self.rig.occluders,
                Occluder(cam, (float(px[k, 0]), float(px[k, 1])), 30.0),
            )
            self.treatment.command("occluders", {"occluders": self.rig.occluders})
            text = f"target {positioned.reference_ids[k]} occluded in camera {cam}"
        elif action == "reflection":
            contents = sim.cameras.contents
            kinds = set(contents.distractors) ^ {DistractorKind.GLOSSY_WOOD}
            sim.cameras.set_contents(replace(contents, distractors=frozenset(kinds)))
            self.treatment.command("contents", {"contents": sim.cameras.contents})
            text = "stray reflection " + ("on" if DistractorKind.GLOSSY_WOOD in kinds else "off")
        elif action in ("freeze", "drop", "desync"):
            grabs = 200 if amount is None else int(amount)
            kind, what = {
                "freeze": (CameraFaultKind.FREEZE, "frozen"),
                "drop": (CameraFaultKind.MISSING, "dropped"),
                "desync": (CameraFaultKind.DESYNC, "desynchronised"),
            }[action]
            if not self.treatment.command("fault", {"kind": kind, "camera": cam, "grabs": grabs}):
                self.rig.inject(kind, cam, grabs)
            text = f"camera {cam} {what} for {grabs} grabs"
        elif action == "clear":
            self.rig.occluders = ()
            self.rig.clear_faults()
            contents = sim.cameras.contents
            sim.cameras.set_contents(replace(contents, distractors=frozenset()))
            if self.treatment.command("occluders", {"occluders": ()}):
                self.treatment.command("clear_faults", {})
                self.treatment.command("contents", {"contents": sim.cameras.contents})
            text = "occlusions, reflections and camera faults cleared"
        else:
            raise InputError(
                f"unknown simulation {action!r} "
                "(move_patient, occlude, reflection, freeze, drop, desync, clear)",
                field="action",
            )
        self.audit(viewer, "simulation: " + action, {"camera": cam, "amount": amount, "what": text})
        self.treatment.log(f"simulation ({viewer.name}): {text}")
        return text

    # ------------------------------------------------------------------ records
    def records(self) -> dict[str, Any]:
        """Patients, plans, runs, logins and actions (:func:`spg.console.records.records`)."""
        return records.records(self.store)

    def report(self, kind: str, record_id: int) -> str:
        """The text report of a positioning or monitoring run (as ``spg report``)."""
        return records.report(self.store, kind, record_id)

    def monitoring_png(self, record_id: int, directory: Path) -> bytes:
        """The monitoring trace plot (as ``spg report monitoring --plot``) as PNG bytes."""
        return records.monitoring_png(self.store, record_id, directory)

    # ------------------------------------------------------------------ status
    def session_view(self) -> dict[str, Any]:
        """Where the session stands (what the stages need next)."""
        s = self.ctx.session
        return {
            "cameras": list(self.ctx.camera_names),
            "calibrations": dict(s.calibrations),
            "calibration_check": s.calibration_check is not None
            and s.calibration_check == s.current,
            "accepted": self.stages.accepted(),
            "system_check": s.system_check is not None and s.system_check == s.current,
            "positioned": s.positioned_plan is not None,
            "simulated": self.sim is not None,
            "qa_notice": self.qa.notice,
        }
