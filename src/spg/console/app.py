"""The console's HTTP API and WebSocket (FastAPI; the OpenAPI page is ``/docs``).

Every route is thin: it authenticates the viewer (cookie), checks the CSRF token of a
state-changing request, calls one method of :class:`~spg.console.server.ConsoleServer` (which
calls the workflow) and returns JSON.  Refusals keep the workflow's own message: a stage out of
order answers 409 with the text the command line prints after ``spg: error:``.

The routes by thesis section: the live view's threshold (§4.2.3); calibration — capture and
identify, rename, eliminate, compute (§8.1.2-8.1.5); the system check (§8.3); positioning —
the plan, naming by click, position, "Move chair" (§8.4.1-8.4.5); monitoring and "Stop" (§8.5).
"""

# No "from __future__ import annotations" here: FastAPI reads the routes' annotations at
# definition time, and the dependencies (Seen, Acting) are local to create_app.
import asyncio
import contextlib
import json
import tempfile
import threading
import time
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Annotated, Any

from fastapi import Depends, FastAPI, Request, Response, WebSocket, WebSocketDisconnect
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, JSONResponse, PlainTextResponse
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, Field

from spg.console.server import ConsoleServer, Refused
from spg.console.users import LoginRefused, Permission, Role, Viewer
from spg.errors import InputError, SPGError, StageRefused
from spg.workflow.session import Stage

__all__ = ["COOKIE", "create_app"]

#: The session cookie's name.
COOKIE = "spg_session"
STATIC = Path(str(resources.files("spg.console") / "static"))


class Login(BaseModel):
    """A login."""

    name: str = Field(max_length=64)
    password: str = Field(max_length=1024)


class Setup(BaseModel):
    """The first admin, with the setup token the console printed."""

    token: str = Field(max_length=128)
    name: str = Field(max_length=64)
    password: str = Field(max_length=1024)


class NewUser(BaseModel):
    """A user to create (admin)."""

    name: str = Field(max_length=64)
    role: str
    password: str = Field(max_length=1024)


class Threshold(BaseModel):
    """A camera's threshold for the binary view (None: the suggestion)."""

    camera: str
    threshold: int | None = None


class Detection(BaseModel):
    """A detection of a camera, with the name the operator gives it (None: not named)."""

    camera: str
    detection: int
    target: str | None = None


class PlanChoice(BaseModel):
    """The patient's plan, by its key in the console's list."""

    plan: str


class PositionRequest(BaseModel):
    """Start positioning with the named entry point (default the plan's first)."""

    entry: str | None = None


class MoveDecision(BaseModel):
    """The therapist's answer to the pending chair move."""

    confirm: bool


class QARequest(BaseModel):
    """A QA run: daily, monthly or annual, optionally only the named tests."""

    frequency: str
    tests: list[str] = Field(default_factory=list, max_length=20)


class QAAcknowledgement(BaseModel):
    """A physicist's review of a failed QA run."""

    run: int
    reason: str = Field(max_length=2000)


class CameraSetting(BaseModel):
    """A camera control (gain, offset) set to a value, where the camera supports it."""

    camera: str
    name: str
    value: float


class Simulation(BaseModel):
    """A simulation-panel action: move_patient (amount mm), occlude, reflection, freeze, drop,
    desync (amount grabs), clear.
    """

    action: str
    camera: str | None = None
    amount: float | None = None


#: The shortest interval between two monitoring states sent to one page when only the frame
#: changed (s): 25 a second; a change of the permit, the run or the events goes at once.
STATE_PERIOD_S = 0.04


def create_app(server: ConsoleServer, *, secure_cookies: bool = False) -> FastAPI:
    """The FastAPI application of ``server``.

    Parameters
    ----------
    server : ConsoleServer
    secure_cookies : bool
        Mark the session cookie ``Secure`` (when served over TLS).
    """
    app = FastAPI(
        title="SPG operator console",
        description="Stereo-photogrammetric patient positioning and monitoring (docs/CONSOLE.md).",
        version="1",
    )
    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.exception_handler(SPGError)
    async def _spg_error(request: Request, exc: SPGError) -> JSONResponse:
        status = (
            409 if isinstance(exc, StageRefused) else 400 if isinstance(exc, InputError) else 503
        )
        return JSONResponse({"detail": str(exc)}, status_code=status)

    @app.exception_handler(Refused)
    async def _refused(request: Request, exc: Refused) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=exc.status)

    @app.exception_handler(LoginRefused)
    async def _login_refused(request: Request, exc: LoginRefused) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=exc.status)

    def viewer(request: Request) -> Viewer:
        return server.users.viewer(request.cookies.get(COOKIE))

    def acting(request: Request) -> Viewer:
        v = viewer(request)
        server.users.check_csrf(v, request.headers.get("x-csrf-token"))
        return v

    Seen = Annotated[Viewer, Depends(viewer)]
    Acting = Annotated[Viewer, Depends(acting)]

    def client(request: Request) -> str:
        return request.client.host if request.client is not None else "?"

    # ------------------------------------------------------------------ pages and login
    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    @app.get("/api/state", summary="Whether setup is needed and who is logged in")
    def state(request: Request) -> dict[str, Any]:
        try:
            v: Viewer | None = viewer(request)
        except LoginRefused:
            v = None
        if server.setup_token is not None and server.users.has_users():
            server.setup_token = None  # users were added meanwhile (spg users add)
        return {
            "setup_needed": server.setup_token is not None,
            "user": None
            if v is None
            else {"name": v.name, "role": v.role.value, "csrf": v.csrf_token},
            "simulated": server.sim is not None,
            "cameras": list(server.ctx.camera_names),
        }

    @app.post("/api/setup", summary="Create the first admin with the one-time setup token")
    def setup(body: Setup) -> dict[str, str]:
        server.create_first_admin(body.token, body.name, body.password)
        return {"created": body.name}

    @app.post("/api/login", summary="Log in (sets the HttpOnly session cookie)")
    def login(body: Login, request: Request, response: Response) -> dict[str, str]:
        token, v = server.users.login(body.name, body.password, client(request))
        response.set_cookie(
            COOKIE,
            token,
            max_age=int(server.users.session_ttl_s),
            httponly=True,
            samesite="strict",
            secure=secure_cookies,
            path="/",
        )
        return {"name": v.name, "role": v.role.value, "csrf": v.csrf_token}

    @app.post("/api/logout", summary="End the session")
    def logout(v: Acting, response: Response) -> dict[str, bool]:
        server.users.logout(v)
        response.delete_cookie(COOKIE, path="/")
        return {"ok": True}

    @app.post("/api/users", summary="Create or replace a user (admin)")
    def add_user(body: NewUser, v: Acting) -> dict[str, str]:
        server.require(v, Permission.USERS, "managing users")
        server.users.add_user(body.name, Role.parse(body.role), body.password, by=v.name)
        server.audit(v, "users: user added", {"name": body.name, "role": body.role})
        return {"created": body.name}

    @app.get("/api/users", summary="The users (admin)")
    def users(v: Seen) -> list[dict[str, Any]]:
        server.require(v, Permission.USERS, "managing users")
        return [
            {"name": u.name, "role": u.role, "active": u.active, "by": u.created_by}
            for u in server.store.console_users()
        ]

    # ------------------------------------------------------------------ the session
    @app.get("/api/session", summary="Where the treatment session stands")
    def session(v: Seen) -> dict[str, Any]:
        return server.session_view()

    @app.post("/api/threshold", summary="The live view's threshold for a camera")
    def threshold(body: Threshold, v: Acting) -> dict[str, bool]:
        server.set_threshold(v, body.camera, body.threshold)
        return {"ok": True}

    # ------------------------------------------------------------------ calibration
    st = server.stages

    def stage(
        v: Viewer, action: str, step: Callable[[], Any], needs: Stage | None = None, **detail: Any
    ) -> Any:
        return server.run_stage(v, action, step, detail, needs=needs)

    @app.get("/api/calibration", summary="The captured identification and the DLT results")
    def calibration(v: Seen) -> dict[str, Any]:
        return st.calibration_view()

    @app.post("/api/calibration/capture", summary="Calibrate: capture and identify")
    def calibration_capture(v: Acting) -> dict[str, Any]:
        stage(v, "calibration: images captured", st.capture_calibration)
        return st.calibration_view()

    @app.post("/api/calibration/rename", summary="Rename a detected control target")
    def calibration_rename(body: Detection, v: Acting) -> dict[str, Any]:
        if not body.target:
            raise InputError("give the target's name", field="target")
        target = body.target
        stage(
            v,
            "calibration: identification changed",
            lambda: st.rename(body.camera, body.detection, target),
            camera=body.camera,
            detection=body.detection,
            target=target,
        )
        return st.calibration_view()

    @app.post("/api/calibration/not-a-target", summary="Eliminate a non-target")
    def calibration_not_target(body: Detection, v: Acting) -> dict[str, Any]:
        stage(
            v,
            "calibration: identification changed",
            lambda: st.not_a_target(body.camera, body.detection),
            camera=body.camera,
            detection=body.detection,
            target=None,
        )
        return st.calibration_view()

    @app.post("/api/calibration/compute", summary="The DLT of every camera and the check")
    def calibration_compute(v: Acting) -> dict[str, Any]:
        stage(v, "calibration: computed", st.compute_calibration)
        return st.calibration_view()

    @app.post("/api/calibration/accept", summary="A physicist accepts the calibrations")
    def calibration_accept(v: Acting) -> dict[str, Any]:
        server.require(v, Permission.ACCEPT, "accepting a calibration")
        st.accept(v.name)
        return st.calibration_view()

    # ------------------------------------------------------------------ system check
    @app.get("/api/system-check", summary="The last system check of this console")
    def system_view(v: Seen) -> dict[str, Any] | None:
        return st.system_view()

    @app.post("/api/system-check", summary="Chair targets at zero against their survey")
    def system_check(v: Acting) -> dict[str, Any] | None:
        stage(v, "system check: run", st.system_check, Stage.SYSTEM_CHECK)
        return st.system_view()

    # ------------------------------------------------------------------ positioning
    @app.get("/api/positioning", summary="Plans, the naming, iterations and the pending move")
    def positioning(v: Seen) -> dict[str, Any]:
        return st.positioning_view()

    @app.post("/api/positioning/plan", summary="Choose the plan; propose the naming")
    def positioning_plan(body: PlanChoice, v: Acting) -> dict[str, Any]:
        stage(
            v,
            "positioning: plan chosen",
            lambda: st.identify(body.plan),
            Stage.POSITIONING,
            plan=body.plan,
        )
        return st.positioning_view()

    @app.post("/api/positioning/name", summary="Name a reference target by click")
    def positioning_name(body: Detection, v: Acting) -> dict[str, Any]:
        edit = st.name_reference(body.camera, body.detection, body.target)
        server.audit(v, "positioning: identification changed", edit)
        return st.positioning_view()

    @app.post("/api/positioning/start", summary="Position: confirm the naming and align")
    def positioning_start(body: PositionRequest, v: Acting) -> dict[str, Any]:
        server.require(v, Permission.OPERATE, "positioning")
        if server.treatment.running:
            raise StageRefused("monitoring is running: press Stop first")
        if not server.rig.owner.acquire(timeout=30.0):
            raise StageRefused("the cameras are busy with another stage")
        try:
            server.handover.require()  # the devices back from the last monitoring process
            server.ctx.operator = v.name
            st.start_positioning(body.entry, server.rig.owner.release)
        except BaseException as exc:
            server.rig.owner.release()
            if isinstance(exc, StageRefused):
                server.audit(v, "positioning: refused", {"reason": str(exc)})
            raise
        server.audit(v, "positioning: started", {"plan": st.plan_key, "edited": st.naming_edited})
        return st.positioning_view()

    @app.post("/api/positioning/move", summary="Move chair: confirm (or refuse) the pending move")
    def positioning_move(body: MoveDecision, v: Acting) -> dict[str, Any]:
        server.require(v, Permission.OPERATE, "moving the chair")
        st.chair.decide(body.confirm, v.name)
        if not body.confirm:
            server.audit(v, "positioning: chair move refused", {})
        return st.positioning_view()

    # ------------------------------------------------------------------ monitoring
    @app.get("/api/monitoring", summary="The beam permit, displacements and the event log")
    def monitoring(v: Seen) -> dict[str, Any]:
        return server.treatment.view()

    @app.post("/api/monitoring/start", summary="Start monitoring: the loop raises the permit")
    def monitoring_start(v: Acting) -> dict[str, Any]:
        server.start_monitoring(v)
        return server.treatment.view()

    @app.post("/api/monitoring/stop", summary="Stop: hold the beam now")
    def monitoring_stop(v: Acting) -> dict[str, Any]:
        server.require(v, Permission.OPERATE, "Stop")
        server.treatment.stop(v.name)
        return server.treatment.view()

    # ------------------------------------------------------------------ simulation
    @app.post("/api/simulation", summary="The simulation panel (physicist, simulated room)")
    def simulation(body: Simulation, v: Acting) -> dict[str, str]:
        return {"done": server.simulate(v, body.action, body.camera, body.amount)}

    # ------------------------------------------------------------------ records
    @app.get("/api/records", summary="Plans, positioning and monitoring runs, logins, actions")
    def records(v: Seen) -> dict[str, Any]:
        server.require(v, Permission.RECORDS, "the records")
        return server.records()

    @app.get("/api/reports/{kind}/{record_id}", summary="A text report, as spg report prints")
    def report(kind: str, record_id: int, v: Seen) -> PlainTextResponse:
        server.require(v, Permission.RECORDS, "the records")
        return PlainTextResponse(server.report(kind, record_id))

    @app.get("/api/reports/monitoring/{record_id}/plot.png", summary="A monitoring trace plot")
    def report_plot(record_id: int, v: Seen) -> Response:
        server.require(v, Permission.RECORDS, "the records")
        with tempfile.TemporaryDirectory() as tmp:
            data = server.monitoring_png(record_id, Path(tmp))
        return Response(data, media_type="image/png")

    @app.post("/api/audit/verify", summary="Verify the hash-chained audit of the records")
    def audit_verify(v: Acting) -> dict[str, Any]:
        server.require(v, Permission.RECORDS, "the records")
        report = server.store.verify()
        server.audit(v, "records: audit verified", {"ok": report.ok})
        return {"ok": report.ok, "entries": report.entries, "problem": report.reason}

    # ------------------------------------------------------------------ QA (physicist)
    @app.get("/api/qa", summary="The QA tests, the runs with results and reviews, the gate")
    def qa(v: Seen) -> dict[str, Any]:
        server.require(v, Permission.RECORDS, "the QA records")
        return server.qa.view()

    @app.post("/api/qa/run", summary="Run QA tests as spg qa daily|monthly|annual does")
    def qa_run(body: QARequest, v: Acting) -> dict[str, Any]:
        return server.run_qa(v, body.frequency, body.tests)

    @app.post("/api/qa/acknowledge", summary="A physicist acknowledges a failed QA run")
    def qa_acknowledge(body: QAAcknowledgement, v: Acting) -> dict[str, Any]:
        ack = server.acknowledge_qa(v, body.run, body.reason)
        return {"acknowledgement": ack, "notice": server.qa.notice}

    @app.get("/api/qa/trend/{name}", summary="A QA test's values over its runs (spg qa trend)")
    def qa_trend(name: str, v: Seen) -> dict[str, Any]:
        server.require(v, Permission.RECORDS, "the QA records")
        return server.qa.trend(name)

    @app.get("/api/qa/reports/{run_id}", summary="A QA run's HTML report (spg qa report)")
    def qa_report(run_id: int, v: Seen) -> Response:
        server.require(v, Permission.RECORDS, "the QA records")
        return Response(server.qa.report(run_id), media_type="text/html")

    # ------------------------------------------------------------------ camera controls
    @app.post("/api/camera-control", summary="Set a camera's gain or offset (where supported)")
    def camera_control(body: CameraSetting, v: Acting) -> dict[str, Any]:
        return server.set_camera_control(v, body.camera, body.name, body.value)

    # ------------------------------------------------------------------ live data
    cache: dict[str, Any] = {"key": None, "text": ""}
    cache_lock = threading.Lock()

    def status_key() -> tuple[Any, ...]:
        """What the monitoring state's JSON depends on; ``urgent(key)`` is all but the frame."""
        tr = server.treatment
        version, _ = tr.frames.get()
        return (
            id(tr.frames),
            version,
            tr.permit(),
            tr.running,
            len(tr.events),
            tr.events[-1].at_s if tr.events else 0.0,
            tr.connections,
            st.chair.pending is not None,
            st.positioning_running(),
            server.qa.notice,
        )

    def urgent(key: tuple[Any, ...]) -> tuple[Any, ...]:
        return key[:1] + key[2:]  # the permit, the run, the events, ...: not the frame

    def status_text(key: tuple[Any, ...]) -> str:
        """The monitoring state as JSON, built once per key for every browser, when the first
        page's sender is about to send it (so ``pushed_at_ms`` is the push).
        """
        tr = server.treatment
        with cache_lock:
            if cache["key"] != key:
                cache["text"] = json.dumps(
                    {
                        "type": "status",
                        **tr.view(),
                        "chair_move_pending": key[7],
                        "positioning_running": key[8],
                        "qa_notice": key[9],
                        "pushed_at_ms": time.time() * 1e3,  # the hop before the browser
                    }
                )
                cache["key"] = key
            return str(cache["text"])

    @app.websocket("/ws")
    async def live(websocket: WebSocket) -> None:
        origin = websocket.headers.get("origin")
        host = websocket.headers.get("host")
        if origin is not None and host is not None and origin.split("://", 1)[-1] != host:
            await websocket.close(code=4403)
            return
        try:
            await run_in_threadpool(server.users.viewer, websocket.cookies.get(COOKIE))
        except LoginRefused:
            await websocket.close(code=4401)
            return
        await websocket.accept()
        server.treatment.connected()
        closed = asyncio.Event()

        # A permit change or a decided frame wakes this sender at once (the monitoring
        # process's pipe reader sets the event); the rest (live images, the event log) is
        # looked at every 10 ms.  The state goes first, and a live image is sent only when the
        # page has drawn the one before ("live-ack"): a page that draws slowly gets fewer
        # images, never a queue of them in the connection ahead of a permit change.  A state
        # that differs from the last one sent only by its frame (the permit, the run, the
        # events unchanged) waits for the next STATE_PERIOD_S slot of the clock (the same
        # slots for every page, so they share one JSON) and goes as the newest then: a page is
        # woken at most 25 times a second by frames, at once by a change.
        loop = asyncio.get_running_loop()
        changed = asyncio.Event()
        acked = asyncio.Event()
        acked.set()

        # The page says whether it shows camera images ("images on"/"images off": its screen
        # and visibility); live images are made and sent only while some page does.
        viewing = [False]

        def view(on: bool) -> None:
            if on != viewing[0]:
                viewing[0] = on
                server.treatment.viewing(on)

        async def receive() -> None:
            with contextlib.suppress(WebSocketDisconnect, RuntimeError):
                while True:
                    text = await websocket.receive_text()
                    if text == "live-ack":
                        acked.set()
                        changed.set()
                    elif text in ("images on", "images off"):
                        view(text == "images on")
                        changed.set()
            closed.set()
            changed.set()

        reader = asyncio.create_task(receive())
        stop_waking = server.treatment.on_change(lambda: loop.call_soon_threadsafe(changed.set))
        try:
            live_version = 0
            last_key: tuple[Any, ...] | None = None
            last_slot = -1
            while not closed.is_set():
                key = status_key()
                slot = int(loop.time() // STATE_PERIOD_S)
                if key != last_key and (
                    last_key is None or urgent(key) != urgent(last_key) or slot != last_slot
                ):
                    last_key, last_slot = key, slot
                    await websocket.send_text(status_text(key))
                version, message = server.live.slot.get()
                if (
                    viewing[0]
                    and version != live_version
                    and message is not None
                    and acked.is_set()
                ):
                    live_version = version
                    acked.clear()
                    await websocket.send_bytes(message)  # binary: JSON header + JPEGs
                    continue  # the state may have changed while the image went out
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(changed.wait(), 0.01)
                changed.clear()
        except (WebSocketDisconnect, RuntimeError):
            pass  # the browser went away; ``finally`` applies the disconnect policy
        finally:
            stop_waking()
            reader.cancel()
            view(False)
            server.treatment.disconnected()

    return app
