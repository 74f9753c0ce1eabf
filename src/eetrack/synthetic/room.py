"""The synthetic room: a random box room with tiles, posters and furniture, ray cast once.

A box room of about 13 x 14 x 3 m centred at the origin, drawn from a random generator: a tiled
floor, walls with posters, a door, skirting boards and lines, furniture against the walls and a
ceiling with light panels, all textured with one tileable band-limited noise image. It is ray
cast once per camera (:func:`room_background`) along the rays of
:func:`eetrack.synthetic.render.pixel_rays`; the body is composited over it per frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eetrack.geometry.cameras import Camera
from eetrack.synthetic.render import pixel_rays

__all__ = ["room_background"]


def _noise_image(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Tileable band-limited noise in about [-1, 1], shape (size, size), float32."""
    freq = np.fft.fftfreq(size)
    fx, fy = np.meshgrid(freq, freq)
    spectrum = (rng.normal(size=(size, size)) + 1j * rng.normal(size=(size, size))) / (
        np.hypot(fx, fy) * size + 2.0) ** 1.3
    noise = np.real(np.fft.ifft2(spectrum))
    return (noise / (3.0 * noise.std())).astype(np.float32)


def _sample(noise: np.ndarray, a: np.ndarray, b: np.ndarray, period_m: float) -> np.ndarray:
    """Bilinear samples of a tileable noise image at surface coordinates ``(a, b)`` (metres)."""
    n = noise.shape[0]
    fa, fb = a * (n / period_m), b * (n / period_m)
    ia, ib = np.floor(fa).astype(np.int64), np.floor(fb).astype(np.int64)
    wa, wb = fa - ia, fb - ib
    ia, ib = ia % n, ib % n
    ja, jb = (ia + 1) % n, (ib + 1) % n
    return ((1 - wb) * ((1 - wa) * noise[ib, ia] + wa * noise[ib, ja])
            + wb * ((1 - wa) * noise[jb, ia] + wa * noise[jb, ja]))


@dataclass(frozen=True, eq=False)
class _Room:
    """The random room: its size, surface colours, wall decorations and furniture."""

    half_x_m: float
    half_y_m: float
    height_m: float
    tile_m: float
    floor_bgr: np.ndarray  # (3,)
    wall_bgr: np.ndarray  # (4, 3): walls x-, x+, y-, y+
    posters: list  # per wall: list of (s0, s1, z0, z1, colour (3,), pattern, freq)
    lines: list  # per wall: list of (horizontal?, position, width, colour)
    boxes: np.ndarray  # (B, 2, 3) min and max corners
    box_bgr: np.ndarray  # (B, 3)
    noise: np.ndarray  # (256, 256)
    tile_jitter: np.ndarray  # (16, 16)

    @classmethod
    def random(cls, rng: np.random.Generator) -> _Room:
        half_x, half_y = rng.uniform(6.3, 7.0), rng.uniform(6.3, 7.5)
        posters, lines = [], []
        for wall in range(4):
            half_len = half_y if wall < 2 else half_x
            items = []
            for _ in range(rng.integers(5, 10)):
                width, height = rng.uniform(0.4, 1.6), rng.uniform(0.3, 1.2)
                s0 = rng.uniform(-half_len, half_len - width)
                z0 = rng.uniform(0.5, 2.6 - height)
                items.append((s0, s0 + width, z0, z0 + height, rng.uniform(20, 235, 3),
                              int(rng.integers(3)), rng.uniform(4, 25)))
            if rng.random() < 0.6:  # a door
                s0 = rng.uniform(-half_len + 0.5, half_len - 1.5)
                items.append((s0, s0 + 0.9, 0.0, 2.05, rng.uniform(30, 120, 3), 0, 0.0))
            posters.append(items)
            lines.append([(True, 0.0, 0.12, rng.uniform(20, 90, 3))]  # skirting board
                         + [(bool(rng.integers(2)), rng.uniform(-half_len, half_len)
                             if rng.random() < 0.5 else rng.uniform(0.3, 2.8),
                             rng.uniform(0.01, 0.05), rng.uniform(0, 255, 3))
                            for _ in range(rng.integers(2, 6))])
        boxes, colours = [], []
        for _ in range(rng.integers(3, 7)):
            size = np.array([rng.uniform(0.4, 1.5), rng.uniform(0.3, 0.7), rng.uniform(0.4, 1.8)])
            wall = rng.integers(4)
            if wall < 2:  # against x = -+half_x: depth along x
                size = size[[1, 0, 2]]
                x = (-half_x + size[0] / 2) if wall == 0 else (half_x - size[0] / 2)
                centre = np.array([x, rng.uniform(-half_y + 1, half_y - 1), size[2] / 2])
            else:
                y = (-half_y + size[1] / 2) if wall == 2 else (half_y - size[1] / 2)
                centre = np.array([rng.uniform(-half_x + 1, half_x - 1), y, size[2] / 2])
            boxes.append([centre - size / 2, centre + size / 2])
            colours.append(rng.uniform(30, 220, 3))
        return cls(
            half_x_m=float(half_x), half_y_m=float(half_y), height_m=float(rng.uniform(2.9, 3.4)),
            tile_m=float(rng.uniform(0.3, 0.6)), floor_bgr=rng.uniform(60, 200, 3),
            wall_bgr=rng.uniform(120, 230, (4, 3)), posters=posters, lines=lines,
            boxes=np.array(boxes), box_bgr=np.array(colours), noise=_noise_image(rng),
            tile_jitter=rng.uniform(0.85, 1.15, (16, 16)),
        )

    def render(self, eye: np.ndarray, rays: np.ndarray) -> np.ndarray:
        """BGR float image of the empty room, shape (H, W, 3)."""
        h, w = rays.shape[:2]
        dist = np.full((h, w), np.inf)
        surface = np.full((h, w), -1, dtype=np.int64)  # 0-3 walls, 4 floor, 5 ceiling, 6+ box
        with np.errstate(divide="ignore", invalid="ignore"):
            planes = ((0, -self.half_x_m), (0, self.half_x_m), (1, -self.half_y_m),
                      (1, self.half_y_m), (2, 0.0), (2, self.height_m))
            for k, (axis, value) in enumerate(planes):
                s = (value - eye[axis]) / rays[..., axis]
                take = (s > 0) & (s < dist)
                dist[take], surface[take] = s[take], k
            for k, (lo, hi) in enumerate(self.boxes):
                s0, s1 = (lo - eye) / rays, (hi - eye) / rays
                near = np.minimum(s0, s1).max(axis=-1)
                far = np.maximum(s0, s1).min(axis=-1)
                take = (near < far) & (near > 0) & (near < dist)
                dist[take], surface[take] = near[take], 6 + k
        X = eye + dist[..., None] * rays
        image = np.zeros((h, w, 3))
        shade_wall = (0.78, 0.86, 0.72, 0.92)
        for k in range(4):
            m = surface == k
            s_coord = X[m][:, 1] if k < 2 else X[m][:, 0]
            image[m] = self._wall(k, s_coord, X[m][:, 2]) * shade_wall[k]
        m = surface == 4
        image[m] = self._floor(X[m][:, 0], X[m][:, 1])
        m = surface == 5
        image[m] = self._ceiling(X[m][:, 0], X[m][:, 1])
        for k in range(len(self.boxes)):
            m = surface == 6 + k
            lo, hi = self.boxes[k]
            Xm = X[m]
            face = np.argmin(np.minimum(np.abs(Xm - lo), np.abs(Xm - hi)), axis=1)
            rows = np.arange(face.size)
            tex = 1.0 + 0.15 * _sample(self.noise, Xm[rows, (face + 1) % 3],
                                       Xm[rows, (face + 2) % 3], 1.3)
            image[m] = self.box_bgr[k] * (np.array([0.75, 0.85, 1.0])[face] * tex)[:, None]
        return image

    def _floor(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        i = np.floor(x / self.tile_m).astype(np.int64)
        j = np.floor(y / self.tile_m).astype(np.int64)
        jitter = self.tile_jitter[i % 16, j % 16]
        fx, fy = x / self.tile_m - i, y / self.tile_m - j
        grout = np.minimum(np.minimum(fx, 1 - fx), np.minimum(fy, 1 - fy)) * self.tile_m < 0.008
        tex = jitter * (1.0 + 0.18 * _sample(self.noise, x, y, 2.1)) * np.where(grout, 0.55, 1.0)
        return self.floor_bgr * tex[:, None] * 0.95

    def _ceiling(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        fx, fy = np.mod(x, 1.2) / 1.2, np.mod(y, 1.2) / 1.2
        panel = (np.abs(fx - 0.5) < 0.25) & (np.abs(fy - 0.5) < 0.12)
        value = np.where(panel, 250.0, 200.0) * (1.0 + 0.05 * _sample(self.noise, x, y, 3.0))
        return np.repeat(value[:, None], 3, axis=1)

    def _wall(self, wall: int, s: np.ndarray, z: np.ndarray) -> np.ndarray:
        colour = self.wall_bgr[wall] * (1.0 + 0.08 * _sample(self.noise, s, z, 1.7))[:, None]
        for s0, s1, z0, z1, bgr, pattern, freq in self.posters[wall]:
            m = (s >= s0) & (s <= s1) & (z >= z0) & (z <= z1)
            border = np.minimum(np.minimum(s[m] - s0, s1 - s[m]),
                                np.minimum(z[m] - z0, z1 - z[m])) < 0.025
            if pattern == 1:  # stripes
                inner = 0.75 + 0.25 * np.sign(np.sin(freq * (s[m] + 0.5 * z[m])))
            elif pattern == 2:  # a picture: coarse noise
                inner = 1.0 + 0.5 * _sample(self.noise, s[m] + s0, z[m], 0.8)
            else:
                inner = np.ones(np.count_nonzero(m))
            colour[m] = np.where(border[:, None], 0.35 * bgr, bgr * inner[:, None])
        for horizontal, position, width, bgr in self.lines[wall]:
            coord = z if horizontal else s
            m = np.abs(coord - position - width / 2) <= width / 2
            colour[m] = bgr
        return colour


def room_background(camera: Camera, rng: np.random.Generator, rays: np.ndarray | None = None
                    ) -> np.ndarray:
    """The empty room seen by a camera (ray cast, no sensor noise).

    A box room of about 13 x 14 x 3 m centred at the origin: a tiled floor (z = 0), walls with
    posters, a door, skirting boards and lines, furniture against the walls (outside a radius of
    5 m from the origin, so it never hides the capture volume), a ceiling with light panels.

    Parameters
    ----------
    camera : Camera
    rng : numpy.random.Generator
        Draws the room; generators in the same state give the same room, so give every camera of a
        rig one in the same state.
    rays : ndarray of shape (H, W, 3), optional
        :func:`eetrack.synthetic.render.pixel_rays` of the camera.

    Returns
    -------
    ndarray of shape (H, W, 3), uint8
        BGR image.
    """
    rays = pixel_rays(camera) if rays is None else rays
    image = _Room.random(rng).render(camera.centre, rays)
    return np.clip(image + 0.5, 0, 255).astype(np.uint8)
