"""Reading and writing 8-bit grey images (PNG and whatever Pillow reads), and scene files.

This is the one module of :mod:`spg.imaging` that touches files; the rest takes arrays.  Every
failure — a missing or unreadable file, a file that is not an image, a colour or palette image,
a bit depth other than 8, an empty image — raises :class:`~spg.errors.InputError` naming the file.
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from PIL import Image, UnidentifiedImageError

from spg import inputs
from spg.errors import InputError, ShapeError
from spg.imaging._checks import GreyImage, as_grey
from spg.imaging.scene import Scene, parse_scene
from spg.outputs import private_file

__all__ = ["load_scene", "read_grey", "write_grey", "write_rgb"]

# Pillow modes that are grey but not 8 bits deep, and what to call them in the message.
_OTHER_DEPTHS = {
    "1": "1-bit",
    "I;16": "16-bit",
    "I;16L": "16-bit",
    "I;16B": "16-bit",
    "I;16N": "16-bit",
    "I": "32-bit integer",
    "F": "32-bit float",
}


def read_grey(path: str | Path) -> GreyImage:
    """Read an 8-bit grey image file into a ``(H, W)`` uint8 array (rows, columns).

    Parameters
    ----------
    path : str or Path
        The image file (PNG, TIFF, BMP, PGM … anything Pillow decodes as mode ``L``).

    Raises
    ------
    InputError
        Naming the file: missing, unreadable, not a regular file, not an image, not grey, not
        8-bit, empty, or larger than :data:`spg.inputs.MAX_IMAGE_PIXELS` (checked in the header,
        before decoding: a decompression bomb is refused unread).
    """
    source = str(path)
    data = inputs.read_bytes(path, max_bytes=2 * inputs.MAX_IMAGE_PIXELS)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            img = Image.open(io.BytesIO(data))
        with img:
            inputs.check_image_size(img.width, img.height, source)
            img.load()
            mode = img.mode
            if mode in _OTHER_DEPTHS:
                raise InputError(
                    f"wrong bit depth: a {_OTHER_DEPTHS[mode]} image (mode {mode}); "
                    "an 8-bit grey image is needed",
                    source=source,
                )
            if mode != "L":
                raise InputError(
                    f"not a grey image (mode {mode}); an 8-bit grey image is needed",
                    source=source,
                )
            array = np.array(img, dtype=np.uint8)
    except InputError:
        raise
    except FileNotFoundError:
        raise InputError("no such file", source=source) from None
    except IsADirectoryError:
        raise InputError("is a directory, not an image file", source=source) from None
    except PermissionError:
        raise InputError("permission denied", source=source) from None
    except UnidentifiedImageError:
        raise InputError("not an image file Pillow can read", source=source) from None
    except (Image.DecompressionBombError, Image.DecompressionBombWarning) as exc:
        raise InputError(
            f"claims more pixels than SPG reads (decompression bomb?): {exc}", source=source
        ) from None
    except (OSError, ValueError, SyntaxError) as exc:  # truncated or corrupt data
        raise InputError(f"cannot decode the image: {exc}", source=source) from None
    if array.size == 0:
        raise InputError("the image is empty", source=source)
    return np.ascontiguousarray(array)


def write_grey(path: str | Path, image: NDArray[np.uint8]) -> None:
    """Write a ``(H, W)`` uint8 image as an 8-bit grey file (format from the suffix, e.g. PNG)."""
    grey = as_grey(image)
    _save(Image.fromarray(grey), path)


def write_rgb(path: str | Path, image: NDArray[np.uint8]) -> None:
    """Write a ``(H, W, 3)`` uint8 RGB image (an overlay) to ``path``."""
    rgb = np.asarray(image)
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.size == 0:
        raise ShapeError(f"an RGB image must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    _save(Image.fromarray(np.ascontiguousarray(rgb)), path)


def _format(path: str | Path) -> str:
    """PIL's format name for the file's suffix (PIL needs it to write to an open file)."""
    suffix = Path(path).suffix.lower()
    name = Image.registered_extensions().get(suffix)
    if name is None:
        raise ValueError(f"unknown file extension: {suffix or '(none)'}")
    return name


def _save(img: Image.Image, path: str | Path) -> None:
    try:
        with private_file(path, "wb") as handle:
            img.save(handle, format=_format(path))
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(f"cannot write the image: {exc}", source=str(path)) from None


def load_scene(path: str | Path) -> Scene:
    """Read and parse a scene file."""
    return parse_scene(inputs.read_json(path), str(path))
