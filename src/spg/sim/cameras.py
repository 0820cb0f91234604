"""Simulated cameras: the room of :mod:`spg.room.model` rendered by :mod:`spg.imaging.synth`.

:class:`SimulatedCameras` is a frame source (:class:`~spg.devices.rig.FrameSource`); wrapped in
a :class:`~spg.devices.rig.GuardedRig` (see :func:`simulated_rig`) it is a camera rig like any
other.  Each grab renders, for every camera, the targets present (control frame, chair targets,
the patient's reference targets) at the current pose:

* the chair's pose comes from an injected callable returning ``beam_from_patient`` (e.g. the
  simulated chair's true, load-deformed pose), identity by default;
* the head rides on the chair (``room.patient_from_scan``) and a :class:`PatientMotionModel` adds
  drift, sway and sudden movements, evaluated at each frame's capture time;
* only targets a camera really sees are drawn (incidence and occlusion by the head,
  :mod:`spg.room.visibility`); switched-on distractors are projected into each image.

The cameras are synchronised: one trigger, one capture time for all.  With no clock the time is
virtual (frame *k* at ``k / frame_rate``); with a clock each grab waits for the next trigger and a
consumer slower than the frame rate sees frame numbers skip — dropped frames, which the guard
reports.

A frame-path latency (:attr:`SimulatedCameras.latency_s`, a QA defect of docs/QA.md) renders
the room as it was that long before the frame's time stamp: the chair's pose from the history of
earlier grabs and the patient's motion at the earlier time.

Target faults (:class:`~spg.sim.camera_faults.TargetFault`, set by
:meth:`SimulatedCameras.disturb`): one target hidden from one camera, or touched there by a stray
reflection, while every other camera sees it as it is — the faults only the monitoring loop's
own checks can catch.  Lights off is :meth:`SimulatedCameras.set_contents` with
``ring_lights=False``.

Speed: each camera's background (ambient light, distractors, vignetting and a few independent
noise realisations) is prepared once (:class:`~spg.imaging.synth.FrameRenderer`); a frame then
costs only the targets' neighbourhoods.  Consecutive frames never reuse a noise realisation, so an
honest simulated frame never looks frozen to the guard.  Everything is deterministic for a seed.
In the console's monitoring process the render is the cameras' work, not the grabbing thread's:
a grab from the loop's real-time thread renders on a thread of the process's ordinary scheduling,
on the loop's CPU (:meth:`SimulatedCameras.render_at_ordinary_priority`,
:mod:`spg.devices.ordinary`), as a real camera exposes in its own hardware while the grab waits.
"""

from __future__ import annotations

import bisect
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from spg.devices.frame_guard import GuardSettings
from spg.devices.ordinary import OrdinaryWorker
from spg.devices.protocols import CameraControl, Frame
from spg.devices.rig import GuardedRig, checked_setting, no_control
from spg.errors import InputError
from spg.geometry.camera import Camera
from spg.geometry.frames import RigidTransform
from spg.imaging import distractors as synth_distractors
from spg.imaging.synth import (
    Discs,
    FrameRenderer,
    Lighting,
    RenderQuality,
    RenderSettings,
    RenderTruth,
)
from spg.room.elements import Distractor, DistractorKind
from spg.room.model import (
    MountingError,
    Room,
    Scene,
    SceneContents,
    cameras_by_name,
    perturbed_camera,
)
from spg.sim.camera_faults import TargetFault, TargetFaultKind, draw_reflection
from spg.sim.patient_motion import PatientMotionModel

__all__ = ["PoseSource", "SimulatedCameras", "SimulatedGrab", "simulated_rig"]

#: Returns the chair's current ``beam_from_patient``: a RigidTransform or a 4×4 array.
PoseSource = Callable[[], "RigidTransform | NDArray[np.float64]"]

# A glossy highlight is seen by cameras within this angle of the surface normal (the specular
# lobe of varnished wood under a light on the camera).
_GLOSSY_LOBE_DEG = 35.0
# The neck: rotations of the head turn about a point this far below the head's centre, mm.
_NECK_BELOW_HEAD_MM = 110.0


@dataclass(frozen=True)
class SimulatedGrab:
    """What the simulator rendered for one grab (the truth behind the frames).

    Attributes
    ----------
    frame_number : int
    timestamp_s : float
    beam_from_patient : RigidTransform
        The chair's pose used.
    head_motion : RigidTransform
        The patient's displacement on top of the chair (``beam_from_beam``).
    beam_from_scan : RigidTransform
        The head's true pose: ``head_motion @ beam_from_patient @ room.patient_from_scan``.
    renders : Mapping[str, RenderTruth]
        Per camera: ids, projected and ellipse centres (pixels) of the targets drawn.
    """

    frame_number: int
    timestamp_s: float
    beam_from_patient: RigidTransform
    head_motion: RigidTransform
    beam_from_scan: RigidTransform
    renders: Mapping[str, RenderTruth]


def _as_pose(value: object) -> RigidTransform:
    if isinstance(value, RigidTransform):
        if (value.target, value.source) != ("beam", "patient"):
            raise InputError(f"the pose source must give beam_from_patient, not {value.name}")
        return value
    return RigidTransform(
        source="patient", target="beam", matrix=np.asarray(value, dtype=np.float64)
    )


class SimulatedCameras:
    """Frame source rendering the simulated room (see the module notes).

    Parameters
    ----------
    room : Room
    seed : int
        Seeds the camera errors and every noise realisation.
    camera_seeds : Mapping[str, int], optional
        A seed per camera (``room.toml``'s ``seed``), combined with ``seed``; default the
        camera's position in the grab order.
    true_cameras : Mapping[str, Camera], optional
        The cameras as they really are, by the room's camera names.  Default: each nominal
        station camera displaced by a seeded mounting error (:func:`~spg.room.model.
        perturbed_camera`), which is what calibration must find.
    mounting_error : MountingError, optional
        How the default true cameras differ from the design (default ``MountingError()``;
        ``MountingError.none()`` renders with the nominal cameras).
    patient_pose : callable, optional
        Returns the chair's current ``beam_from_patient``; identity (axis origin) by default.
    contents : SceneContents
        What is in the room (default the patient in the chair).
    motion : PatientMotionModel, optional
        The patient's motion, starting at the first frame (see :meth:`set_motion`).
    clock : callable, optional
        Monotonic seconds; ``None`` for virtual time.
    sleep : callable, optional
        Waits for a number of seconds (default :func:`time.sleep`), used with ``clock``.
    frame_rate_hz : float, optional
        Trigger rate; default the slowest camera's frame rate.
    settings : RenderSettings, optional
        Sensor, optics and quality (default FAST with 2× supersampling); the lighting is set
        from the room's ring light.
    """

    def __init__(
        self,
        room: Room,
        *,
        seed: int = 0,
        camera_seeds: Mapping[str, int] | None = None,
        true_cameras: Mapping[str, Camera] | None = None,
        mounting_error: MountingError | None = None,
        patient_pose: PoseSource | None = None,
        contents: SceneContents | None = None,
        motion: PatientMotionModel | None = None,
        clock: Callable[[], float] | None = None,
        sleep: Callable[[float], None] | None = None,
        frame_rate_hz: float | None = None,
        settings: RenderSettings | None = None,
    ) -> None:
        self.room = room
        seeds = dict(camera_seeds or {})
        unknown = sorted(set(seeds) - set(room.camera_names))
        if unknown:
            raise InputError(f"no camera {', '.join(unknown)} in the room", field="camera_seeds")
        keys = {n: [int(seed), int(seeds.get(n, k))] for k, n in enumerate(room.camera_names)}
        if true_cameras is None:
            nominal = room.nominal_cameras()
            true_cameras = {
                n: perturbed_camera(c, np.random.default_rng([*keys[n], 1]), mounting_error)
                for n, c in nominal.items()
            }
        self.true_cameras = cameras_by_name(room, true_cameras)
        for name, cam in self.true_cameras.items():
            if cam.pixel is None:
                raise InputError(f"camera {name} has no pixel geometry", field="true_cameras")
        self._rngs = {n: np.random.default_rng([*keys[n], 0]) for n in room.camera_names}
        rates = room.frame_rates_hz()
        rate = float(frame_rate_hz) if frame_rate_hz is not None else min(rates.values())
        if not math.isfinite(rate) or rate <= 0:
            raise InputError(f"must be positive, got {frame_rate_hz}", field="frame_rate_hz")
        self.frame_interval_s = 1.0 / rate
        self._pose_source = patient_pose
        self._contents = contents if contents is not None else SceneContents.treatment()
        self._clock = clock
        self._sleep = sleep if sleep is not None else time.sleep
        self._start_s = clock() if clock is not None else 0.0
        self._index = -1
        self._settings = (
            settings
            if settings is not None
            else RenderSettings(quality=RenderQuality.FAST, supersample=2)
        )
        self._motion: PatientMotionModel | None = None
        self._motion_start_s: float | None = None
        if motion is not None:
            self.set_motion(motion)
        # Per camera, the prepared backgrounds of the last two scenes (lights on and off, a
        # distractor on and off): switching back is then free.
        self._renderers: dict[str, dict[tuple[object, ...], list[FrameRenderer]]] = {}
        self._last_pick: dict[str, int] = {}
        self.last: SimulatedGrab | None = None
        self.latency_s = 0.0
        """Frame-path latency: each frame shows the room this long before its time stamp, s."""
        self._pose_times: list[float] = []
        self._poses: list[RigidTransform] = []
        self._buffer_frames = 0
        self._target_faults: tuple[TargetFault, ...] = ()
        self._settings_by_camera: dict[str, dict[str, float]] = {}  # gain/offset (set_control)
        # Where a grab from a thread raised for real time renders (render_at_ordinary_priority):
        # None, on the grabbing thread.
        self._sensor: OrdinaryWorker | None = None

    # ------------------------------------------------------------------ control
    @property
    def cameras(self) -> tuple[str, ...]:
        """Camera names in grab order."""
        return self.room.camera_names

    @property
    def contents(self) -> SceneContents:
        """What is in the room now."""
        return self._contents

    def set_contents(self, contents: SceneContents) -> None:
        """Change what is in the room (frame on its mounts, chair, patient, distractors)."""
        self._contents = contents

    @property
    def target_faults(self) -> tuple[TargetFault, ...]:
        """The target faults applied to every grab from now on (see the module notes)."""
        return self._target_faults

    def disturb(self, *faults: TargetFault) -> None:
        """Apply these target faults to every grab from now on (none: clear them)."""
        for fault in faults:
            if fault.camera not in self.room.camera_names:
                raise InputError(f"no camera {fault.camera!r} in the room", field="camera")
        self._target_faults = tuple(faults)

    def set_motion(self, motion: PatientMotionModel | None, start_s: float | None = None) -> None:
        """Let the patient move by ``motion`` from ``start_s`` (default: the next frame's time)."""
        self._motion = motion
        if motion is None:
            self._motion_start_s = None
        else:
            self._motion_start_s = start_s if start_s is not None else self._next_time()[1]

    def set_clock(
        self,
        clock: Callable[[], float] | None,
        sleep: Callable[[float], None] | None = None,
        *,
        buffer_frames: int = 0,
    ) -> None:
        """Trigger on ``clock`` from now on (``None``: virtual time); frame numbers continue.

        The next frame is taken at once; reset the rig's guard afterwards (the time stamps jump).
        With ``buffer_frames`` the frame grabber queues that many frames for a late consumer, as a
        grabber's ring buffer does: a late frame arrives late with its own time stamp instead of
        being dropped, until the consumer falls more than the buffer behind.
        """
        if buffer_frames < 0:
            raise InputError(f"must be >= 0, got {buffer_frames}", field="buffer_frames")
        self._buffer_frames = int(buffer_frames)
        next_index = self._index + 1
        self._clock = clock
        self._sleep = sleep if sleep is not None else time.sleep
        self._start_s = clock() - next_index * self.frame_interval_s if clock is not None else 0.0
        self._pose_times.clear()
        self._poses.clear()

    def _delayed_support(self, stamp: float, support: RigidTransform) -> RigidTransform:
        """The chair's pose ``latency_s`` before ``stamp`` (from the grabs' history)."""
        self._pose_times.append(stamp)
        self._poses.append(support)
        if len(self._poses) > 512:
            del self._pose_times[:256], self._poses[:256]
        if self.latency_s <= 0.0:
            return support
        k = bisect.bisect_right(self._pose_times, stamp - self.latency_s + 1e-9) - 1
        return self._poses[max(k, 0)]

    def _next_time(self) -> tuple[int, float]:
        """Index and capture time of the next trigger (without waiting)."""
        index = self._index + 1
        if self._clock is not None:
            now = self._clock() - self._start_s
            due = math.ceil(now / self.frame_interval_s - 1e-9)
            if due - index > self._buffer_frames:
                index = max(index, due)
        return index, self._start_s + index * self.frame_interval_s

    def support_pose(self) -> RigidTransform:
        """The chair's pose now (from the pose source)."""
        if self._pose_source is None:
            return RigidTransform.identity(source="patient", target="beam")
        return _as_pose(self._pose_source())

    def head_motion(self, timestamp_s: float, beam_from_patient: RigidTransform) -> RigidTransform:
        """The patient's displacement at ``timestamp_s`` (identity without motion)."""
        if self._motion is None or self._motion_start_s is None:
            return RigidTransform.identity(source="beam", target="beam")
        head_centre = self.room.beam_from_scan(beam_from_patient).apply(
            self.room.head.shape.centre[None]
        )[0]
        neck = head_centre - np.array([0.0, _NECK_BELOW_HEAD_MM, 0.0])
        return self._motion.at(timestamp_s - self._motion_start_s, pivot_mm=neck)

    # ------------------------------------------------------------------ rendering
    def _lighting(self, scene: Scene) -> Lighting:
        ring = self.room.ring_light
        black = self._settings.sensor.black_level_dn
        level = (
            ring.target_intensity
            if scene.ring_lights
            else replace(ring, on=False).lit_target_intensity()
        )
        return Lighting(
            target_level_dn=max(level - black, 0.0),
            reference_distance_mm=2800.0,
            retro_exponent=self._settings.lighting.retro_exponent,
            ambient_dn=max(ring.background_intensity - black, 0.0),
        )

    def _image_distractors(
        self, camera: Camera, distractors: Sequence[Distractor]
    ) -> list[synth_distractors.Distractor]:
        assert camera.pixel is not None
        sh = camera.pixel.sh
        f = abs(camera.interior.c)
        out: list[synth_distractors.Distractor] = []
        for d in distractors:
            to_cam = camera.exterior.centre - d.centre
            dist = float(np.linalg.norm(to_cam))
            if not camera.in_front(d.centre[None])[0]:
                continue
            if d.kind is DistractorKind.GLOSSY_WOOD:
                angle = math.degrees(math.acos(np.clip(d.normal @ to_cam / dist, -1.0, 1.0)))
                if angle > _GLOSSY_LOBE_DEG:
                    continue
                centre, up = camera.project_pixel(
                    np.vstack([d.centre, d.centre + np.array([0.0, 10.0, 0.0])])
                )
                length = d.size_mm * f / dist / sh
                direction = up - centre
                out.append(
                    synth_distractors.GlossyReflection(
                        (float(centre[0]), float(centre[1])),
                        max(length, 2.0),
                        max(length / 3.0, 1.0),
                        math.degrees(math.atan2(direction[1], direction[0])),
                        d.intensity,
                    )
                )
            else:
                n = d.normal
                helper = np.array([0.0, 1.0, 0.0]) if abs(n[1]) < 0.9 else np.array([1.0, 0, 0])
                u = np.cross(n, helper)
                u /= np.linalg.norm(u)
                v = np.cross(n, u)
                half = 0.5 * d.size_mm
                corners = d.centre + half * np.array([u + v, u - v, -u - v, -u + v])
                if not np.all(camera.in_front(corners)):
                    continue
                polygon = camera.project_pixel(corners)
                out.append(synth_distractors.SunPatch(polygon, d.intensity, 3.0))
        return out

    def _renderer(self, name: str, scene: Scene) -> FrameRenderer:
        camera = self.true_cameras[name]
        drawn = self._image_distractors(camera, scene.distractors)
        key = (scene.ring_lights, tuple(_distractor_key(d) for d in drawn))
        cached = self._renderers.setdefault(name, {})
        bank = cached.get(key)
        if bank is None:
            settings = replace(self._settings, lighting=self._lighting(scene))
            assert camera.pixel is not None
            # Independent noise realisations of the background, each its own renderer, so that
            # consecutive frames never repeat one (the guard would call that a frozen camera).
            count = 3 if camera.pixel.width * camera.pixel.height <= 1_100_000 else 2
            rng = self._rngs[name]
            bank = [FrameRenderer(camera, settings, drawn, rng, bank_size=1) for _ in range(count)]
            while len(cached) >= 2:
                del cached[next(iter(cached))]
            cached[key] = bank
            self._last_pick.pop(name, None)
        else:
            cached[key] = cached.pop(key)  # the most recently used last
        last = self._last_pick.get(name)
        rng = self._rngs[name]
        pick = int(rng.integers(len(bank) - 1)) if len(bank) > 1 else 0
        if last is not None and len(bank) > 1 and pick >= last:
            pick += 1
        self._last_pick[name] = pick
        return bank[pick]

    # ------------------------------------------------------------------ gain and offset
    def controls(self, camera: str) -> tuple[CameraControl, ...]:
        """Every simulated camera has a gain (×0.25-4) and an offset (±100 grey levels),
        applied to the rendered grey values: ``clip(gain·g + offset, 0, 255)``.
        """
        if camera not in self.cameras:
            raise InputError(f"no camera {camera!r}; cameras: {', '.join(self.cameras)}")
        now = self._settings_by_camera.get(camera, {})
        return (
            CameraControl("gain", now.get("gain", 1.0), 0.25, 4.0, 0.05, "×"),
            CameraControl("offset", now.get("offset", 0.0), -100.0, 100.0, 1.0, "grey levels"),
        )

    def set_control(self, camera: str, name: str, value: float) -> CameraControl:
        """Set the gain or offset of ``camera`` from the next frame on."""
        control = next((c for c in self.controls(camera) if c.name == name), None)
        if control is None:
            raise no_control(camera, name)
        self._settings_by_camera.setdefault(camera, {})[name] = checked_setting(
            camera, control, value
        )
        return next(c for c in self.controls(camera) if c.name == name)

    def _adjusted(self, camera: str, image: np.ndarray) -> np.ndarray:
        now = self._settings_by_camera.get(camera)
        if not now or (now.get("gain", 1.0) == 1.0 and now.get("offset", 0.0) == 0.0):
            return image
        grey = image.astype(np.float32) * now.get("gain", 1.0) + now.get("offset", 0.0)
        return np.clip(np.rint(grey), 0, 255).astype(np.uint8)

    def render_at_ordinary_priority(self) -> None:
        """From now on a grab from a thread raised for real time renders on a thread of this
        thread's (ordinary) scheduling, on the CPU the grabbing thread is on, while the grab
        waits (:class:`~spg.devices.ordinary.OrdinaryWorker` with ``follow``), as a real camera
        exposes in its own hardware.  The console's monitoring process asks for it, so that the
        render neither holds a core at ``SCHED_FIFO`` ahead of the console and the browsers nor
        competes with them on the other CPUs: it takes the loop's CPU while the loop waits
        (docs/CONSOLE.md, "The loop on a CPU of its own").  ``spg demo`` and ``spg monitor`` keep
        the render on the loop's thread, where other load on the machine cannot slow the frames
        (their heartbeat is 100 ms).  The images are the same, frame for frame, wherever they
        render.
        """
        if self._sensor is None:
            self._sensor = OrdinaryWorker("simulated camera sensor", follow=True)

    def read(self) -> tuple[Frame, ...]:
        """Render one synchronised frame per camera (see :meth:`render_at_ordinary_priority`)."""
        if self._sensor is None:
            return self._render()
        return self._sensor.call(self._render)

    def _render(self) -> tuple[Frame, ...]:
        index, stamp = self._next_time()
        if self._clock is not None:
            wait = stamp - self._clock()
            if wait > 0:
                self._sleep(wait)
        self._index = index
        support = self._delayed_support(stamp, self.support_pose())
        motion = self.head_motion(stamp - self.latency_s, support)
        scene = self.room.scene(self._contents, support, motion)
        frames = []
        truths: dict[str, RenderTruth] = {}
        for name in self.cameras:
            camera = self.true_cameras[name]
            seen = self.room.visible_targets(camera, scene)
            faults = [f for f in self._target_faults if f.camera == name]
            keep = np.array(
                [
                    not any(f.kind is TargetFaultKind.OCCLUDED and f.target == i for f in faults)
                    for i in seen.ids
                ],
                dtype=bool,
            )
            ids = tuple(i for i, k in zip(seen.ids, keep, strict=True) if k)
            discs = Discs(ids, seen.points[keep], seen.normals[keep], seen.diameters_mm[keep])
            rendering = self._renderer(name, scene).render(discs, self._rngs[name])
            image = rendering.image
            for fault in faults:
                if fault.kind is TargetFaultKind.REFLECTION and fault.target in ids:
                    k = ids.index(fault.target)
                    distance = float(np.linalg.norm(discs.centres[k] - camera.exterior.centre))
                    assert camera.pixel is not None
                    radius = 0.5 * discs.diameters[k] * abs(camera.interior.c) / distance
                    centre = rendering.truth.ellipse_px[k]
                    image = draw_reflection(image, centre, radius / camera.pixel.sh, fault)
            truths[name] = rendering.truth
            frames.append(Frame(name, index, stamp, self._adjusted(name, image)))
        self.last = SimulatedGrab(
            frame_number=index,
            timestamp_s=stamp,
            beam_from_patient=support,
            head_motion=motion,
            beam_from_scan=motion @ self.room.beam_from_scan(support),
            renders=truths,
        )
        return tuple(frames)

    def close(self) -> None:
        """Drop the prepared backgrounds and end the sensor's thread."""
        self._renderers.clear()
        if self._sensor is not None:
            self._sensor.close()


def _distractor_key(d: synth_distractors.Distractor) -> tuple[object, ...]:
    if isinstance(d, synth_distractors.GlossyReflection):
        return ("glossy", round(d.centre[0], 1), round(d.centre[1], 1), round(d.length, 1))
    return (type(d).__name__, tuple(np.round(d.polygon, 1).ravel().tolist()), d.level)


def simulated_rig(
    room: Room,
    *,
    settings: GuardSettings | None = None,
    **kwargs: Any,
) -> GuardedRig:
    """A guarded rig of :class:`SimulatedCameras` (keyword arguments go to the cameras).

    The guard checks against the simulator's frame interval; ``rig.source`` is the simulator
    (to move the scene, set motion, read the truth).
    """
    source = SimulatedCameras(room, **kwargs)
    if settings is None:
        settings = GuardSettings(frame_interval_s=source.frame_interval_s)
    return GuardedRig(source, settings)
