"""The scene file that ``spg render`` reads: a camera, its targets and rendering options (JSON).

The format is documented in ``docs/IMAGING.md``; :func:`spg.imaging.io.load_scene` reads the
file, :func:`parse_scene` checks the decoded object.  Millimetres and degrees throughout; every
unknown key, missing field or ill-typed value raises :class:`~spg.errors.InputError` naming the
file and the key (``camera.interior.c``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from spg.errors import InputError, SPGError
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.distortion import BrownDistortion
from spg.geometry.pixel import PixelGeometry
from spg.imaging.distractors import (
    DiffuseSurface,
    Distractor,
    GlossyReflection,
    SunPatch,
    random_distractors,
)
from spg.imaging.synth import (
    Discs,
    Lighting,
    Optics,
    Rendering,
    RenderQuality,
    RenderSettings,
    Sensor,
    render,
    target_boxes,
)

__all__ = ["Scene", "parse_scene", "render_scene"]


@dataclass(frozen=True)
class Scene:
    """A parsed scene file.

    Attributes
    ----------
    camera : Camera
    discs : Discs
    settings : RenderSettings
    distractors : tuple of Distractor, or None
        Explicit distractors; ``None`` with ``random_distractors`` set draws them from the seed.
    random_distractors : bool
    seed : int
    source : str
    """

    camera: Camera
    discs: Discs
    settings: RenderSettings
    distractors: tuple[Distractor, ...]
    random_distractors: bool
    seed: int
    source: str


#: Largest image side a scene may ask for, pixels: the rendered image and its float working
#: copies must fit in memory (8192² float32 is 256 MiB; SPG's cameras are 512 × 512).
MAX_IMAGE_SIDE = 8192


class _Reader:
    """Typed access to one JSON object, with errors that name the file and the key path."""

    def __init__(self, obj: Any, path: str, source: str) -> None:
        if not isinstance(obj, Mapping):
            raise InputError("must be a JSON object", source=source, field=path or None)
        self.obj = obj
        self.path = path
        self.source = source
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def fail(self, name: str, message: str) -> InputError:
        return InputError(message, source=self.source, field=self.key(name))

    def has(self, name: str) -> bool:
        return name in self.obj

    def raw(self, name: str, default: Any = ..., *, required: bool = False) -> Any:
        self.used.add(name)
        if name not in self.obj:
            if required or default is ...:
                raise self.fail(name, "is missing")
            return default
        return self.obj[name]

    def number(self, name: str, default: float | None = None) -> float:
        value = self.raw(name, ... if default is None else default)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(name, f"must be a number, got {value!r}")
        if not math.isfinite(float(value)):
            raise self.fail(name, "must be finite")
        return float(value)

    def integer(self, name: str, default: int | None = None) -> int:
        value = self.raw(name, ... if default is None else default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(name, f"must be an integer, got {value!r}")
        return int(value)

    def boolean(self, name: str, default: bool) -> bool:
        value = self.raw(name, default)
        if not isinstance(value, bool):
            raise self.fail(name, f"must be true or false, got {value!r}")
        return value

    def vector(self, name: str, length: int | None = 3) -> list[float]:
        value = self.raw(name)
        ok = isinstance(value, list) and all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in value
        )
        if not ok or (length is not None and len(value) != length):
            want = f"a list of {length} numbers" if length else "a list of numbers"
            raise self.fail(name, f"must be {want}, got {value!r}")
        return [float(v) for v in value]

    def points(self, name: str) -> np.ndarray:
        value = self.raw(name)
        ok = isinstance(value, list) and all(
            isinstance(p, list)
            and len(p) == 2
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in p)
            for p in value
        )
        if not ok or len(value) < 3:
            raise self.fail(name, "must be a list of at least 3 [column, row] pairs")
        return np.array(value, dtype=np.float64)

    def child(self, name: str, default: Any = ...) -> _Reader:
        return _Reader(self.raw(name, default), self.key(name), self.source)

    def done(self) -> None:
        unknown = sorted(set(self.obj) - self.used)
        if unknown:
            raise self.fail(unknown[0], "unknown key")


def _camera(r: _Reader) -> Camera:
    ri = r.child("interior")
    distortion = None
    if ri.has("distortion"):
        rd = ri.child("distortion")
        distortion = BrownDistortion(*(rd.number(n, 0.0) for n in BrownDistortion.NAMES))
        rd.done()
    interior = Interior(ri.number("c"), ri.number("xp", 0.0), ri.number("yp", 0.0), distortion)
    ri.done()
    re = r.child("exterior")
    if re.has("look_at"):
        exterior = Exterior.look_at(
            re.vector("centre"),
            re.vector("look_at"),
            re.vector("up") if re.has("up") else (0, 1, 0),
        )
    else:
        exterior = Exterior(
            re.number("X"),
            re.number("Y"),
            re.number("Z"),
            math.radians(re.number("omega")),
            math.radians(re.number("kappa")),
            math.radians(re.number("phi")),
        )
    re.done()
    rp = r.child("pixel")
    width, height = rp.integer("width"), rp.integer("height")
    for name, value in (("width", width), ("height", height)):
        if value > MAX_IMAGE_SIDE:
            raise rp.fail(name, f"must be at most {MAX_IMAGE_SIDE} pixels, got {value}")
    pixel = PixelGeometry(
        rp.number("sh"),
        rp.number("sv"),
        rp.number("cx", width / 2.0),
        rp.number("cy", height / 2.0),
        width,
        height,
    )
    rp.done()
    r.done()
    return Camera(interior, exterior, pixel)


def _targets(items: Any, camera: Camera, source: str) -> Discs:
    if not isinstance(items, list) or not items:
        raise InputError("must be a non-empty list of targets", source=source, field="targets")
    ids, centres, normals, diameters, refl = [], [], [], [], []
    for k, item in enumerate(items):
        rt = _Reader(item, f"targets[{k}]", source)
        tid = rt.raw("id")
        if not isinstance(tid, str | int) or isinstance(tid, bool) or str(tid) == "":
            raise rt.fail("id", f"must be a non-empty string or integer, got {tid!r}")
        ids.append(str(tid))
        centre = [rt.number("X"), rt.number("Y"), rt.number("Z")]
        centres.append(centre)
        normal = rt.raw("normal", "camera")
        if normal == "camera":
            normals.append(list(camera.exterior.centre - np.array(centre)))
        else:
            normals.append(rt.vector("normal"))
        diameters.append(rt.number("diameter", 8.0))
        refl.append(rt.number("reflectance", 1.0))
        rt.done()
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise InputError(f"duplicate target id {dup!r}", source=source, field="targets")
    try:
        return Discs(
            tuple(ids), np.array(centres), np.array(normals), np.array(diameters), np.array(refl)
        )
    except InputError as exc:
        raise InputError(exc.detail, source=source, field=f"targets.{exc.field}") from None


def _distractors(value: Any, source: str) -> tuple[tuple[Distractor, ...], bool]:
    if value is False or value is None:
        return (), False
    if value is True or value == "random":
        return (), True
    if not isinstance(value, list):
        raise InputError(
            'must be true, false, "random" or a list', source=source, field="options.distractors"
        )
    out: list[Distractor] = []
    for k, item in enumerate(value):
        rd = _Reader(item, f"options.distractors[{k}]", source)
        kind = rd.raw("type")
        try:
            if kind == "diffuse":
                out.append(DiffuseSurface(rd.points("polygon"), rd.number("level")))
            elif kind == "glossy":
                centre = rd.vector("centre", 2)
                out.append(
                    GlossyReflection(
                        (centre[0], centre[1]),
                        rd.number("length"),
                        rd.number("width"),
                        rd.number("angle", 0.0),
                        rd.number("level"),
                    )
                )
            elif kind == "sun":
                out.append(
                    SunPatch(rd.points("polygon"), rd.number("level"), rd.number("softness", 2.0))
                )
            else:
                raise rd.fail("type", f"must be diffuse, glossy or sun, got {kind!r}")
        except InputError as exc:
            if exc.source is not None:
                raise
            raise rd.fail(exc.field or "type", exc.detail) from None
        rd.done()
    return tuple(out), False


def _settings(r: _Reader) -> RenderSettings:
    quality = r.raw("quality", "exact")
    try:
        q = RenderQuality(quality)
    except ValueError:
        raise r.fail("quality", f"must be exact or fast, got {quality!r}") from None
    sensor = Sensor(
        e_per_dn=r.number("e_per_dn", 40.0),
        read_noise_e=r.number("read_noise", 20.0),
        full_well_e=r.number("full_well", 10_000.0),
        black_level_dn=r.number("black_level", 8.0),
        blooming=r.boolean("blooming", True),
    )
    optics = Optics(r.number("psf_sigma", 0.6), r.number("falloff_exponent", 4.0))
    lighting = Lighting(
        target_level_dn=r.number("target_level", 200.0),
        reference_distance_mm=r.number("reference_distance", 3000.0),
        retro_exponent=r.number("retro_exponent", 1.0),
        ambient_dn=r.number("ambient", 6.0),
    )
    return RenderSettings(
        sensor=sensor,
        optics=optics,
        lighting=lighting,
        quality=q,
        supersample=r.integer("supersample", 8 if q is RenderQuality.EXACT else 4),
        noise=r.boolean("noise", True),
    )


def parse_scene(obj: Any, source: str = "<scene>") -> Scene:
    """Build a :class:`Scene` from the decoded JSON object (see ``docs/IMAGING.md``)."""
    top = _Reader(obj, "", source)
    try:
        camera = _camera(top.child("camera"))
        discs = _targets(top.raw("targets"), camera, source)
        ro = top.child("options", {})
        distractors, randomise = _distractors(ro.raw("distractors", False), source)
        seed = ro.integer("seed", 0)
        if seed < 0:
            raise ro.fail("seed", "must be ≥ 0")
        settings = _settings(ro)
        ro.done()
        top.done()
    except InputError as exc:
        if exc.source is None:
            raise InputError(exc.detail, source=source, field=exc.field) from None
        raise
    except SPGError as exc:  # degenerate camera set-ups and the like
        raise InputError(str(exc), source=source) from None
    return Scene(camera, discs, settings, distractors, randomise, seed, source)


def render_scene(scene: Scene, *, keep_expected: bool = False) -> Rendering:
    """Render a scene with ``numpy.random.default_rng(scene.seed)`` (deterministic)."""
    rng = np.random.default_rng(scene.seed)
    distractors: Sequence[Distractor] = scene.distractors
    if scene.random_distractors:
        assert scene.camera.pixel is not None
        avoid = target_boxes(scene.camera, scene.discs, scene.settings)
        avoid = avoid[avoid[:, 2] > 0]  # only the visible targets' blocks
        distractors = random_distractors(
            rng, scene.camera.pixel.width, scene.camera.pixel.height, avoid=avoid
        )
    return render(
        scene.camera,
        scene.discs,
        scene.settings,
        distractors,
        rng if scene.settings.noise else None,
        keep_expected=keep_expected,
    )
