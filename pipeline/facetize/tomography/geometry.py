"""Parallel-beam projection geometry: view directions, detector frames, pixel grids.

Conventions (the thesis's (I.12)-(I.16), Soussen 2000): a view looks along the unit
direction ``w``; its detector has the orthonormal axes ``u`` and ``v`` with
``u x v = w``; a point ``x`` lands at the detector coordinates ``(x . u, x . v)``, and
pixel ``[i, j]`` is the ray through the detector point ``origin + (i du, j dv)`` (point
detectors: one ray through each pixel centre). A view's image is an array of shape
``(nu, nv)`` indexed ``[i, j]``.

Oblique views (the thesis's Annex D.6): every detector lies in one plane ``z = Z`` and
the rays cross it obliquely. A point ``x`` lands at the plane coordinates
``x_hat = x - (z - Z) cos(theta) tan(phi)``, ``y_hat = y - (z - Z) sin(theta) tan(phi)``
(D.26), which are ``x . u + Z cos(theta) tan(phi)`` and ``x . v + Z sin(theta) tan(phi)``
for the sheared axes ``u = (1, 0, -cos(theta) tan(phi))`` and
``v = (0, 1, -sin(theta) tan(phi))`` (both orthogonal to the rays, neither unit):
`View.on_plane` builds such a view, and the projector, its gradient and the moments
only use ``x . u``, ``x . v`` and ``x . w``, so they need nothing else.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError

#: The nine view directions ``(theta, phi)`` of the thesis's Table VI.1, in radians.
THESIS_ANGLES: tuple[tuple[float, float], ...] = tuple(
    (theta, phi)
    for theta, phi in [
        (np.pi / 4, np.arccos(np.sqrt(3) / 3)),
        (3 * np.pi / 4, np.arccos(np.sqrt(3) / 3)),
        (-np.pi / 4, np.arccos(np.sqrt(3) / 3)),
        (5 * np.pi / 4, np.arccos(np.sqrt(3) / 3)),
        (-np.pi / 2, np.pi / 4),
        (np.pi / 2, np.pi / 4),
        (0.0, np.pi / 4),
        (np.pi, np.pi / 4),
        (0.0, 0.0),
    ]
)


def frame_of_angles(theta: float, phi: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return the view frame ``(w, u, v)`` of the angles ``(theta, phi)``.

    ``w = (sin phi cos theta, sin phi sin theta, cos phi)``,
    ``u = (-cos phi cos theta, -cos phi sin theta, sin phi)``,
    ``v = (sin theta, -cos theta, 0)`` (the thesis's (I.12)-(I.13)); ``(u, v, w)`` is
    direct.

    Parameters
    ----------
    theta, phi : float
        Azimuth and polar angle of the ray direction, in radians.
    """
    w = np.array([np.sin(phi) * np.cos(theta), np.sin(phi) * np.sin(theta), np.cos(phi)])
    u = np.array([-np.cos(phi) * np.cos(theta), -np.cos(phi) * np.sin(theta), np.sin(phi)])
    v = np.array([np.sin(theta), -np.cos(theta), 0.0])
    return w, u, v


def frame_of_direction(direction: Sequence[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return a direct orthonormal frame ``(w, u, v)`` with ``w`` along `direction`.

    The detector axes are those of `frame_of_angles` for the direction's angles, so a
    direction and its angles give the same images.

    Parameters
    ----------
    direction : (3,) float
        Any non-zero vector.
    """
    w = np.asarray(direction, dtype=np.float64)
    norm = float(np.linalg.norm(w)) if w.shape == (3,) else 0.0
    if not np.isfinite(norm) or norm == 0.0:
        raise InputError(f"a view direction must be a finite non-zero 3-vector, got {direction!r}")
    w = w / norm
    phi = float(np.arccos(np.clip(w[2], -1.0, 1.0)))
    theta = float(np.arctan2(w[1], w[0])) if np.hypot(w[0], w[1]) > 0 else 0.0
    _, u, v = frame_of_angles(theta, phi)
    return w, u, v


@dataclass(frozen=True)
class View:
    """One parallel-beam radiograph's geometry.

    Attributes
    ----------
    direction : (3,) float64
        Unit ray direction ``w``.
    u, v : (3,) float64
        Detector axes: a point ``x`` lands at the detector coordinates
        ``(x . u, x . v)``. Orthonormal with ``u x v = w`` for a detector perpendicular
        to the rays; for an oblique detector (`on_plane`) any independent pair
        orthogonal to ``w`` with ``(u x v) . w > 0``.
    origin : (2,) float64
        Detector coordinates of pixel ``[0, 0]``'s centre.
    pitch : (2,) float64
        Pixel pitch ``(du, dv)``, positive.
    size : (int, int)
        Pixels ``(nu, nv)``.
    plane : float or None
        ``Z`` for a view onto the detector plane ``z = Z`` (`on_plane`), else None.
    """

    direction: np.ndarray
    u: np.ndarray
    v: np.ndarray
    origin: np.ndarray
    pitch: np.ndarray
    size: tuple[int, int]
    plane: float | None = None

    def __post_init__(self) -> None:
        frame = np.array([self.u, self.v, self.direction], dtype=np.float64)
        if frame.shape != (3, 3) or not np.all(np.isfinite(frame)):
            raise InputError("a view needs finite 3-vectors direction, u and v")
        if abs(float(np.linalg.norm(frame[2])) - 1.0) > 1e-9:
            raise InputError("a view's direction must be a unit vector")
        scale = float(np.max(np.abs(frame[:2])))
        if self.plane is None and not np.allclose(frame @ frame.T, np.eye(3), atol=1e-9):
            raise InputError("a view's direction, u and v must be orthonormal")
        if np.any(np.abs(frame[:2] @ frame[2]) > 1e-9 * scale):
            raise InputError("a view's detector axes must be orthogonal to its direction")
        if np.linalg.det(frame) <= 1e-12 * scale**2:
            raise InputError("a view's frame must be direct (u x v = direction)")
        if self.plane is not None:
            if isinstance(self.plane, bool) or not np.isfinite(self.plane):
                raise InputError(f"a detector plane must be a finite number, got {self.plane!r}")
            object.__setattr__(self, "plane", float(self.plane))
        pitch = np.asarray(self.pitch, dtype=np.float64)
        if pitch.shape != (2,) or not np.all(np.isfinite(pitch)) or np.any(pitch <= 0):
            raise InputError(f"a pixel pitch must be two positive numbers, got {self.pitch!r}")
        origin = np.asarray(self.origin, dtype=np.float64)
        if origin.shape != (2,) or not np.all(np.isfinite(origin)):
            raise InputError(f"a detector origin must be two finite numbers, got {self.origin!r}")
        size = tuple(int(n) for n in self.size)
        if len(size) != 2 or min(size) < 1:
            raise InputError(f"a detector size must be two positive integers, got {self.size!r}")
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "pitch", pitch)
        object.__setattr__(self, "size", size)
        for name in ("direction", "u", "v"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=np.float64))

    @classmethod
    def from_angles(
        cls,
        theta: float,
        phi: float,
        *,
        origin: Sequence[float],
        pitch: float | Sequence[float],
        size: int | Sequence[int],
    ) -> View:
        """Return the view along the angles ``(theta, phi)`` (radians), see `frame_of_angles`."""
        w, u, v = frame_of_angles(theta, phi)
        return cls(w, u, v, np.asarray(origin), _pair(pitch), _pair_int(size))

    @classmethod
    def from_direction(
        cls,
        direction: Sequence[float],
        *,
        origin: Sequence[float],
        pitch: float | Sequence[float],
        size: int | Sequence[int],
    ) -> View:
        """Return the view along `direction`, see `frame_of_direction`."""
        w, u, v = frame_of_direction(direction)
        return cls(w, u, v, np.asarray(origin), _pair(pitch), _pair_int(size))

    @classmethod
    def on_plane(
        cls,
        theta: float,
        phi: float,
        plane: float,
        *,
        origin: Sequence[float],
        pitch: float | Sequence[float],
        size: int | Sequence[int],
    ) -> View:
        """Return the oblique view along ``(theta, phi)`` onto the detector plane ``z = plane``.

        The thesis's Annex D.6: pixel ``[i, j]`` is the ray along
        ``w = (sin phi cos theta, sin phi sin theta, cos phi)`` through the point
        ``(origin + (i du, j dv), plane)`` of the detector plane (D.26).

        Parameters
        ----------
        theta, phi : float
            Azimuth and polar angle of the rays, radians; ``|phi| < pi / 2`` (the rays
            must cross the plane).
        plane : float
            ``Z``, the height of the detector plane.
        origin : (2,) float
            Plane coordinates ``(x, y)`` of pixel ``[0, 0]``'s centre.
        pitch, size
            As for `from_angles`.
        """
        if not np.cos(phi) > 1e-6:
            raise InputError(f"oblique rays need |phi| < 90 degrees, got phi = {phi!r}")
        w, _, _ = frame_of_angles(theta, phi)
        slope = np.tan(phi) * np.array([np.cos(theta), np.sin(theta)])
        u = np.array([1.0, 0.0, -slope[0]])
        v = np.array([0.0, 1.0, -slope[1]])
        # x_hat = x . u + Z cos(theta) tan(phi) (D.26): the origin in x . u terms.
        shifted = np.asarray(origin, dtype=np.float64) - plane * slope
        return cls(w, u, v, shifted, _pair(pitch), _pair_int(size), float(plane))

    @property
    def plane_origin(self) -> np.ndarray:
        """The plane coordinates of pixel ``[0, 0]``'s centre (oblique views only)."""
        if self.plane is None:
            raise InputError("only a view onto a detector plane has plane coordinates")
        slope = -np.array([self.u[2], self.v[2]])
        return self.origin + self.plane * slope

    @property
    def ray_area(self) -> float:
        """The cross-section of a pixel's beam, perpendicular to the rays.

        ``du dv`` for a perpendicular detector; ``du dv / ((u x v) . w)`` in general
        (``du dv cos(phi)`` onto a plane ``z = Z``): the weight of a pixel in the
        projections' moments (``sum p * ray_area`` is the volume).
        """
        det = float(np.cross(self.u, self.v) @ self.direction)
        return float(self.pitch[0] * self.pitch[1]) / det

    def ray_points(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Return the (k, 3) points with detector coordinates ``(a, b)`` and ``x . w = 0``."""
        dual = np.linalg.inv(np.array([self.u, self.v, self.direction]))  # columns
        return np.outer(a, dual[:, 0]) + np.outer(b, dual[:, 1])

    def centred(self, centre: Sequence[float]) -> np.ndarray:
        """Return the detector origin that puts the 3D point `centre` at the image centre."""
        c = np.asarray(centre, dtype=np.float64)
        middle = (np.asarray(self.size) - 1) / 2.0 * self.pitch
        return np.array([c @ self.u, c @ self.v]) - middle

    def pixel_centres(self) -> np.ndarray:
        """Return the (nu, nv, 2) detector coordinates of the pixel centres."""
        i = self.origin[0] + self.pitch[0] * np.arange(self.size[0])
        j = self.origin[1] + self.pitch[1] * np.arange(self.size[1])
        return np.stack(np.meshgrid(i, j, indexing="ij"), axis=-1)

    def to_detector(self, points: np.ndarray) -> np.ndarray:
        """Return the (n, 3) coordinates ``(x . u, x . v, x . w)`` of (n, 3) points."""
        return np.asarray(points, dtype=np.float64) @ np.column_stack(
            [self.u, self.v, self.direction]
        )


def _pair(value: float | Sequence[float]) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64).reshape(-1)
    return np.repeat(array, 2) if array.size == 1 else array


def _pair_int(value: int | Sequence[int]) -> tuple[int, int]:
    array = np.asarray(value).reshape(-1)
    if array.size == 1:
        array = np.repeat(array, 2)
    return (int(array[0]), int(array[1]))


@dataclass(frozen=True)
class Geometry:
    """The views of one acquisition; every view has the same detector size.

    Attributes
    ----------
    views : tuple of View
    """

    views: tuple[View, ...]

    def __post_init__(self) -> None:
        views = tuple(self.views)
        if not views:
            raise InputError("a geometry needs at least one view")
        if len({view.size for view in views}) != 1:
            raise InputError("every view must have the same detector size")
        object.__setattr__(self, "views", views)

    def __len__(self) -> int:
        return len(self.views)

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(m, nu, nv)``: the shape of the stacked projections."""
        return (len(self.views), *self.views[0].size)

    @property
    def min_pitch(self) -> float:
        """The smallest pixel pitch over the views and their two detector axes."""
        return float(np.min([view.pitch.min() for view in self.views]))

    @property
    def pixel_area(self) -> np.ndarray:
        """The (m,) pixel areas ``du dv`` of the views (in their detector planes)."""
        return np.array([view.pitch[0] * view.pitch[1] for view in self.views])

    @property
    def ray_area(self) -> np.ndarray:
        """The (m,) pixel beam cross-sections perpendicular to the rays (`View.ray_area`)."""
        return np.array([view.ray_area for view in self.views])


def thesis_geometry(
    size: int = 64,
    *,
    lower: Sequence[float] = (0.0, 0.0, 0.0),
    upper: Sequence[float] = (1.0, 1.0, 1.0),
    angles: Sequence[tuple[float, float]] = THESIS_ANGLES,
    plane: float | None = None,
) -> Geometry:
    """Return the thesis's synthetic setting: 9 views (Table VI.1) of ``size x size``.

    Each detector is centred on the box ``[lower, upper]`` and is as wide as the box's
    diagonal, so every ray that meets the box is sampled.

    Parameters
    ----------
    size : int, default 64
        Pixels per detector side.
    lower, upper : (3,) float
        The box holding the object (the unit cube in the thesis).
    angles : sequence of (theta, phi)
        The view directions, radians (default: Table VI.1).
    plane : float, optional
        Put every detector in the plane ``z = plane`` with oblique rays (the thesis's
        own setting, ``z = 1.5``, Annex D.6; `View.on_plane`): each image is centred
        on the shadow of the box's centre, with the pitch divided by ``cos(phi)`` so
        that it still covers the box's (longer) shadow.

    Notes
    -----
    By default each detector is perpendicular to its rays; the thesis's plane
    detectors sample the same rays up to a shear of the pixel lattice.
    """
    lower = np.asarray(lower, dtype=np.float64)
    upper = np.asarray(upper, dtype=np.float64)
    centre = (lower + upper) / 2.0
    pitch = float(np.linalg.norm(upper - lower)) / size
    views = []
    if plane is not None:
        middle = (size - 1) / 2.0 * pitch
        for theta, phi in angles:
            slope = np.tan(phi) * np.array([np.cos(theta), np.sin(theta)])
            shadow = centre[:2] - (centre[2] - plane) * slope  # (D.26) of the centre
            # The shadow of the box is longer along the slope: widen the pitch there so
            # the image still covers it (cos(phi) per unit of the plane).
            stretch = 1.0 / np.cos(phi)
            views.append(
                View.on_plane(
                    theta,
                    phi,
                    plane,
                    origin=shadow - middle * stretch,
                    pitch=pitch * stretch,
                    size=size,
                )
            )
        return Geometry(tuple(views))
    for theta, phi in angles:
        view = View.from_angles(theta, phi, origin=(0.0, 0.0), pitch=pitch, size=size)
        views.append(
            View.from_angles(theta, phi, origin=view.centred(centre), pitch=pitch, size=size)
        )
    return Geometry(tuple(views))
