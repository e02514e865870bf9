"""Reading radiographs: ``VIEWS.json`` with its images (``.npy`` or TIFF).

A ``VIEWS.json`` is an object::

    {
      "angles": "degrees",              # or "radians" (default degrees)
      "pitch": 0.027,                   # default pixel pitch (one number or [du, dv])
      "centre": [0.5, 0.5, 0.5],        # default: every detector centred on this point
      "attenuation": 1.0,               # the images are mu * chord: divided by it
      "views": [
        {"image": "view1.npy", "theta": 45, "phi": 54.7356},
        {"image": "view9.tif", "direction": [0, 0, 1], "origin": [-0.86, -0.86]},
        ...
      ]
    }

Each view has an ``image`` (a path relative to the JSON file: a 2-D ``.npy`` array or
a one-page TIFF, indexed ``[i, j]`` along ``u`` and ``v``), a direction (``theta`` and
``phi``, the thesis's (I.12), or a ``direction`` vector), and optionally its own
``pitch`` and ``origin`` (detector coordinates of pixel ``[0, 0]``'s centre) or
``centre``. Every image must have the same shape, finite values and a positive sum.
The values are line integrals ``-log(I / I0)``; ``attenuation`` turns them into chord
lengths.

The thesis's own acquisition (its Annex D.6): ``"plane": Z`` (at the top, or per view)
puts the detector in the plane ``z = Z`` with oblique rays (`View.on_plane`); pixel
``[i, j]`` is then the ray through the plane point ``origin + (i du, j dv)``, so
``origin`` is in the plane's ``(x, y)`` coordinates, and ``centre`` centres the image on
that point's shadow along the rays (D.26). The direction must cross the plane
(``phi`` under 90 degrees).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .geometry import Geometry, View

IMAGE_SUFFIXES = (".npy", ".tif", ".tiff")


class _ImageError(InputError):
    """An error that names an image file, not the ``VIEWS.json``."""


@dataclass(frozen=True)
class Radiographs:
    """Projections and their geometry, as read from a ``VIEWS.json``.

    Attributes
    ----------
    data : (views, nu, nv) float64
        Chord lengths (images divided by the attenuation).
    geometry : Geometry
    images : tuple of Path
    """

    data: np.ndarray
    geometry: Geometry
    images: tuple[Path, ...]


def read_image(path: Path) -> np.ndarray:
    """Return a 2-D float64 image from a ``.npy`` or TIFF file."""
    suffix = path.suffix.lower()
    if suffix not in IMAGE_SUFFIXES:
        raise InputError(
            f"{path}: unknown image extension {path.suffix!r}; expected .npy, .tif or .tiff"
        )
    if not path.is_file():
        raise InputError(f"{path}: no such image file")
    try:
        if suffix == ".npy":
            image = np.load(path, allow_pickle=False)
        else:
            import tifffile

            image = tifffile.imread(path)
    except InputError:
        raise
    except Exception as err:  # noqa: BLE001 - any reader failure is a bad file
        raise InputError(f"{path}: cannot read the image ({err})") from None
    image = np.asarray(image)
    if image.ndim == 3 and 1 in image.shape:
        image = image.reshape([n for n in image.shape if n != 1] or [1])
    if image.ndim != 2:
        raise InputError(f"{path}: an image must be 2-D, got shape {image.shape}")
    if not (np.issubdtype(image.dtype, np.number) or image.dtype == bool):
        raise InputError(f"{path}: the image holds {image.dtype} values, not numbers")
    image = image.astype(np.float64)
    if not np.all(np.isfinite(image)):
        raise InputError(f"{path}: the image holds NaN or infinite values")
    return image


def _number(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise InputError(f"{what} must be a finite number, got {value!r}")
    return float(value)


def _vector(value: Any, length: int, what: str) -> np.ndarray:
    if isinstance(value, (int, float)) and not isinstance(value, bool) and length == 2:
        value = [value, value]
    if not isinstance(value, list) or len(value) != length:
        raise InputError(f"{what} must be a list of {length} numbers, got {value!r}")
    return np.array([_number(item, what) for item in value])


def read_views(path: str | Path) -> Radiographs:
    """Read a ``VIEWS.json`` and its images (see the module for the format).

    Raises
    ------
    InputError
        ``<file>: <problem>`` for a missing or unreadable file, bad JSON, a missing or
        wrong field, images of different shapes, NaN values or empty images.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    try:
        spec = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise InputError(f"{path}: not valid JSON ({err})") from None
    try:
        return _read_spec(spec, path)
    except _ImageError:
        raise  # already names the image
    except InputError as err:
        raise InputError(f"{path}: {err}") from None


def _read_spec(spec: Any, path: Path) -> Radiographs:
    if not isinstance(spec, dict):
        raise InputError("the file must hold a JSON object with a 'views' list")
    views = spec.get("views")
    if not isinstance(views, list) or not views:
        raise InputError("'views' must be a non-empty list")
    unit = spec.get("angles", "degrees")
    if unit not in ("degrees", "radians"):
        raise InputError(f"'angles' must be 'degrees' or 'radians', got {unit!r}")
    factor = np.pi / 180 if unit == "degrees" else 1.0
    attenuation = _number(spec.get("attenuation", 1.0), "'attenuation'")
    if attenuation <= 0:
        raise InputError(f"'attenuation' must be positive, got {attenuation}")
    images, frames, paths = [], [], []
    for number, item in enumerate(views, start=1):
        where = f"view {number}"
        if not isinstance(item, dict) or "image" not in item:
            raise InputError(f"{where} must be an object with an 'image'")
        if not isinstance(item["image"], str):
            raise InputError(f"{where}: 'image' must be a path")
        image_path = path.parent / item["image"]
        try:
            image = read_image(image_path)
        except InputError as err:
            raise _ImageError(str(err)) from None
        if images and image.shape != images[0].shape:
            raise _ImageError(
                f"{image_path}: the image has shape {image.shape}, view 1 has "
                f"{images[0].shape}; every view must have the same size"
            )
        if image.sum() <= 0:
            raise _ImageError(f"{image_path}: the image is empty (no positive values)")
        images.append(image)
        paths.append(image_path)
        pitch = item.get("pitch", spec.get("pitch"))
        if pitch is None:
            raise InputError(f"{where}: no 'pitch' (give it per view or at the top)")
        pitch = _vector(pitch, 2, f"{where}: 'pitch'")
        if np.any(pitch <= 0):
            raise InputError(f"{where}: 'pitch' must be positive, got {pitch.tolist()}")
        plane = item.get("plane", spec.get("plane"))
        if plane is not None:
            frames.append(_plane_view(item, spec, where, factor, pitch, image.shape, plane))
            continue
        if "direction" in item:
            view = View.from_direction(
                _vector(item["direction"], 3, f"{where}: 'direction'"),
                origin=(0.0, 0.0),
                pitch=pitch,
                size=image.shape,
            )
        elif "theta" in item and "phi" in item:
            view = View.from_angles(
                _number(item["theta"], f"{where}: 'theta'") * factor,
                _number(item["phi"], f"{where}: 'phi'") * factor,
                origin=(0.0, 0.0),
                pitch=pitch,
                size=image.shape,
            )
        else:
            raise InputError(f"{where}: give 'theta' and 'phi', or a 'direction'")
        if "origin" in item:
            origin = _vector(item["origin"], 2, f"{where}: 'origin'")
        else:
            centre = item.get("centre", spec.get("centre"))
            if centre is None:
                raise InputError(f"{where}: no 'origin' or 'centre' for the detector")
            origin = view.centred(_vector(centre, 3, f"{where}: 'centre'"))
        frames.append(View(view.direction, view.u, view.v, origin, view.pitch, view.size))
    data = np.stack(images) / attenuation
    return Radiographs(data, Geometry(tuple(frames)), tuple(paths))


def _plane_view(
    item: dict,
    spec: dict,
    where: str,
    factor: float,
    pitch: np.ndarray,
    shape: tuple[int, ...],
    plane: Any,
) -> View:
    """Return the oblique view of one ``VIEWS.json`` entry onto the plane ``z = plane``."""
    plane = _number(plane, f"{where}: 'plane'")
    if "direction" in item:
        w = _vector(item["direction"], 3, f"{where}: 'direction'")
        norm = float(np.linalg.norm(w))
        if norm == 0:
            raise InputError(f"{where}: 'direction' must be non-zero")
        w = w / norm
        theta = float(np.arctan2(w[1], w[0])) if np.hypot(w[0], w[1]) > 0 else 0.0
        phi = float(np.arccos(np.clip(w[2], -1.0, 1.0)))
    elif "theta" in item and "phi" in item:
        theta = _number(item["theta"], f"{where}: 'theta'") * factor
        phi = _number(item["phi"], f"{where}: 'phi'") * factor
    else:
        raise InputError(f"{where}: give 'theta' and 'phi', or a 'direction'")
    if not np.cos(phi) > 1e-6:
        raise InputError(f"{where}: the rays must cross the detector plane (phi < 90 degrees)")
    if "origin" in item:
        origin = _vector(item["origin"], 2, f"{where}: 'origin'")
    else:
        centre = item.get("centre", spec.get("centre"))
        if centre is None:
            raise InputError(f"{where}: no 'origin' or 'centre' for the detector")
        c = _vector(centre, 3, f"{where}: 'centre'")
        slope = np.tan(phi) * np.array([np.cos(theta), np.sin(theta)])
        shadow = c[:2] - (c[2] - plane) * slope  # (D.26)
        origin = shadow - (np.asarray(shape[:2]) - 1) / 2.0 * pitch
    return View.on_plane(theta, phi, plane, origin=origin, pitch=pitch, size=shape)


def write_views(
    path: str | Path, data: np.ndarray, geometry: Geometry, *, stem: str = "view"
) -> Path:
    """Write projections as ``.npy`` images beside a ``VIEWS.json`` that `read_views` reads.

    Returns the JSON's path. Each view is written with its ``direction`` and ``origin``
    (and, for a view onto a detector plane, its ``plane`` and the origin in the plane's
    coordinates).
    """
    path = Path(path)
    views = []
    for number, (image, view) in enumerate(zip(np.asarray(data), geometry.views), start=1):
        name = f"{stem}{number}.npy"
        np.save(path.parent / name, np.asarray(image, dtype=np.float64))
        entry = {
            "image": name,
            "direction": view.direction.tolist(),
            "origin": view.origin.tolist(),
            "pitch": view.pitch.tolist(),
        }
        if view.plane is not None:
            entry["plane"] = view.plane
            entry["origin"] = view.plane_origin.tolist()
        views.append(entry)
    path.write_text(json.dumps({"views": views}, indent=2))
    return path
