"""Calibration boards rendered into known cameras with lens distortion: calibration ground truth.

Every output pixel is traced back through the lens: its viewing ray (undistorted,
:func:`eetrack.synthetic.render.pixel_rays`) meets the board's plane, and the printed board's
image (:meth:`eetrack.geometry.boards.Board.image`) is sampled there (:func:`cv2.remap`,
bilinear, on an area-filtered copy of about two texture pixels per image pixel). Each pixel is
the mean of 2 x 2 sub-pixel rays (anti-aliasing); a mild Gaussian blur and noise follow. The
board's back and the room are a mid grey.

:func:`board_scene` makes the done-when scene of issue 31: 4 cameras around a room and about 80
board poses, most seen by one camera, some by a pair of neighbours, none by all.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from eetrack.geometry.boards import Board
from eetrack.geometry.cameras import Camera
from eetrack.synthetic.render import pixel_rays

__all__ = ["BoardScene", "board_scene", "render_board", "subpixel_rays"]

#: texture pixels per printed square of the full-resolution board image
TEXTURE_PX_PER_SQUARE = 96
#: sub-pixel offsets of the 2 x 2 anti-aliasing rays
_SUBPIXEL = (-0.25, 0.25)


def subpixel_rays(camera: Camera) -> np.ndarray:
    """The 2 x 2 anti-aliasing rays of every pixel, shape (4, H, W, 3) (world frame)."""
    shifted = []
    for dv in _SUBPIXEL:
        for du in _SUBPIXEL:
            K = camera.K.copy()
            K[0, 2] -= du  # pixel (u, v) of this camera is (u + du, v + dv) of the original
            K[1, 2] -= dv
            shifted.append(pixel_rays(Camera(camera.name, camera.size, K, camera.dist,
                                             camera.R, camera.t)))
    return np.stack(shifted)


def _screen_box(camera: Camera, board: Board, pose: np.ndarray):
    """The pixels ``(u0, u1, v0, v1)`` (half-open) the printed board may cover; None: none."""
    w, h = board.size_m
    m = 0.5 * board.square_m
    edge = np.linspace(0.0, 1.0, 33)[:, None]
    a, b = np.array([-m, -m]), np.array([w + m, h + m])
    outline = np.concatenate([a + edge * [b[0] - a[0], 0], a + edge * [0, b[1] - a[1]],
                              b - edge * [b[0] - a[0], 0], b - edge * [0, b[1] - a[1]]])
    world = np.concatenate([outline, np.zeros((len(outline), 1))], 1) @ pose[:3, :3].T + pose[:3, 3]
    pix, depth = camera.project(world, return_depth=True)
    W, H = camera.size
    if (camera.centre - pose[:3, 3]) @ pose[:3, 2] >= 0:
        return None  # its back faces the camera
    xy = camera.world_to_camera(world)
    radius = np.hypot(xy[:, 0], xy[:, 1]) / np.maximum(xy[:, 2], 1e-9)
    corner = np.hypot(*((np.array(camera.size) - camera.K[:2, 2]) / np.diag(camera.K)[:2]))
    if np.any(depth <= 0.05) or np.any(radius > 1.05 * corner):
        return 0, W, 0, H  # behind the camera or beyond the lens' fold: trace everything
    lo = np.floor(pix.min(0)).astype(int) - 3
    hi = np.ceil(pix.max(0)).astype(int) + 4
    u0, v0 = max(lo[0], 0), max(lo[1], 0)
    u1, v1 = min(hi[0], W), min(hi[1], H)
    return (u0, u1, v0, v1) if u0 < u1 and v0 < v1 else None


def _trace(camera: Camera, board: Board, pose: np.ndarray, rays: np.ndarray) -> np.ndarray:
    """The mean grey level of the board along ``rays`` (S, h, w, 3) of each pixel, (h, w)."""
    R, t = pose[:3, :3], pose[:3, 3]
    normal = R[:, 2]
    centre = camera.centre
    # the texture's resolution: about two texture pixels per image pixel at the board's centre
    centre_px = np.linalg.norm(board.corners.mean(0) @ R.T + t - centre)
    px_per_square = int(np.clip(2 * camera.focal_px * board.square_m / centre_px, 8,
                                TEXTURE_PX_PER_SQUARE))
    full = board.image(TEXTURE_PX_PER_SQUARE)
    scale = px_per_square / TEXTURE_PX_PER_SQUARE
    texture = cv2.resize(full, (round(full.shape[1] * scale), round(full.shape[0] * scale)),
                         interpolation=cv2.INTER_AREA).astype(np.float32)
    margin = 0.5 * px_per_square  # the image's margin is half a square, exactly
    mpp = board.square_m / px_per_square  # metres per texture pixel
    denom = rays @ normal
    s = ((t - centre) @ normal) / np.where(np.abs(denom) < 1e-12, 1e-12, denom)
    local = (centre + s[..., None] * rays - t) @ R  # board coordinates (R^T (X - t))
    front = (s > 0) & (denom > 0)  # the printed face looks along -z: rays that travel +z see it
    mx = np.where(front, local[..., 0] / mpp + margin - 0.5, -1e6).astype(np.float32)
    my = np.where(front, local[..., 1] / mpp + margin - 0.5, -1e6).astype(np.float32)
    return np.mean([cv2.remap(texture, mx[k], my[k], cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=128.0)
                    for k in range(len(rays))], axis=0)


def render_board(camera: Camera, board: Board, pose: np.ndarray, rng: np.random.Generator, *,
                 rays: np.ndarray | None = None, blur_px: float = 0.6,
                 noise: float = 2.0) -> np.ndarray:
    """An image of ``board`` at ``pose`` seen by ``camera``.

    Parameters
    ----------
    camera : Camera
    board : Board
    pose : ndarray of shape (4, 4)
        ``world_from_board``: board coordinates (metres, z = 0 the board) to world.
    rng : numpy.random.Generator
        For the noise.
    rays : ndarray of shape (4, H, W, 3), optional
        :func:`subpixel_rays` of the camera (computed when not given; pass them for many poses).
    blur_px : float
        Gaussian blur sigma, pixels (0: none).
    noise : float
        Standard deviation of the added grey-level noise.

    Returns
    -------
    ndarray of shape (H, W, 3), uint8
        BGR (three equal channels).
    """
    if rays is None:
        rays = subpixel_rays(camera)
    image = np.full(rays.shape[1:3], 128.0, np.float32)
    box = _screen_box(camera, board, pose)
    if box is not None:
        u0, u1, v0, v1 = box
        image[v0:v1, u0:u1] = _trace(camera, board, pose, rays[:, v0:v1, u0:u1])
    if blur_px > 0:
        image = cv2.GaussianBlur(image, (0, 0), blur_px)
    image = image + noise * rng.standard_normal(image.shape)
    grey = np.clip(np.round(image), 0, 255).astype(np.uint8)
    return cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)


@dataclass(frozen=True)
class BoardScene:
    """Cameras and board poses of a synthetic calibration recording.

    Attributes
    ----------
    cameras : list of Camera
        The true cameras.
    board : Board
    poses : ndarray of shape (B, 4, 4)
        ``world_from_board`` of every frame.
    intended : list of tuple of int
        The cameras each pose was placed for (one, or a pair of neighbours); which cameras
        detect the board is up to the detector.
    """

    cameras: list
    board: Board
    poses: np.ndarray
    intended: list


def _facing_pose(board: Board, target: np.ndarray, towards: np.ndarray,
                 rng: np.random.Generator, tilt_deg: tuple[float, float]) -> np.ndarray:
    """A pose with the board's centre at ``target``, its face turned towards ``towards``.

    Then tilted by a random angle in ``tilt_deg`` about a random axis in its plane.
    """
    view = towards - target
    z = -view / np.linalg.norm(view)  # the board's z points away from the viewer
    up = np.array([0.0, 0.0, 1.0])
    x = np.cross(z, up)  # the printed rows level,
    x /= np.linalg.norm(x)
    y = np.cross(z, x)  # board y (down as printed) down
    R = np.stack([x, y, z], axis=1)
    axis_angle = rng.uniform(0, 2 * np.pi)
    tilt = np.deg2rad(rng.uniform(*tilt_deg))
    axis = np.cos(axis_angle) * x + np.sin(axis_angle) * y
    spin = rng.uniform(-0.4, 0.4) * z  # a little roll about the normal
    R = cv2.Rodrigues((tilt * axis + spin).reshape(3, 1))[0] @ R
    pose = np.eye(4)
    pose[:3, :3] = R
    pose[:3, 3] = target - R @ np.array([*(0.5 * np.array(board.size_m)), 0.0])
    return pose


def _sees(camera: Camera, board: Board, pose: np.ndarray, max_angle_deg: float = 65.0) -> bool:
    """Whether the camera sees the whole printed board, face on.

    The board with its margin 20 px inside the image, within the lens' well-behaved field, its
    face turned to the camera by at most ``max_angle_deg``.
    """
    w, h = board.size_m
    m = 0.5 * board.square_m
    outline = np.array([[x, y, 0.0] for x in np.linspace(-m, w + m, 5)
                        for y in np.linspace(-m, h + m, 5)])
    world = outline @ pose[:3, :3].T + pose[:3, 3]
    pix, depth = camera.project(world, return_depth=True)
    xy = camera.world_to_camera(world)
    radius = np.hypot(xy[:, 0] / xy[:, 2], xy[:, 1] / xy[:, 2])
    corner = np.hypot(*((np.array(camera.size) - camera.K[:2, 2]) / np.diag(camera.K)[:2]))
    view = camera.centre - pose[:3, 3]
    cos = -(view @ pose[:3, 2]) / np.linalg.norm(view)  # board z points away from its viewer
    return bool(np.all(depth > 0.3) and np.all(camera.in_image(pix, margin=20))
                and np.all(radius < corner) and cos > np.cos(np.deg2rad(max_angle_deg)))


def _room_cameras(rng: np.random.Generator, size: tuple[int, int], radius_m: float) -> list:
    """4 cameras in the corners of the room, each with its own intrinsics and distortion."""
    w, _ = size
    cameras = []
    for i in range(4):
        a = np.deg2rad(45 + 90 * i)
        eye = np.array([radius_m * np.cos(a), radius_m * np.sin(a), rng.uniform(2.0, 2.4)])
        base = Camera.look_at(f"cam{i + 1}", size, rng.uniform(0.75, 0.95) * w, eye,
                              np.array([0.0, 0.0, 1.0]) + rng.normal(0, 0.2, 3))
        K = base.K.copy()
        K[1, 1] *= 1 + rng.uniform(-0.002, 0.002)
        K[:2, 2] += rng.uniform(-15, 15, 2)
        dist = [rng.uniform(-0.3, -0.15), rng.uniform(0.02, 0.1), *rng.normal(0, 5e-4, 2), 0.0]
        cameras.append(Camera(base.name, size, K, dist, base.R, base.t))
    return cameras


def _placement(cameras: list, intended: tuple, board: Board, rng: np.random.Generator):
    """A random board centre, the point it faces and its tilt range for the intended cameras."""
    if len(intended) == 2:
        mid = 0.5 * (cameras[intended[0]].centre + cameras[intended[1]].centre)
        target = mid * [rng.uniform(0.2, 0.6), rng.uniform(0.2, 0.6), 0] + [
            *rng.normal(0, 0.3, 2), rng.uniform(0.7, 1.6)]
        return target, mid, (0.0, 25.0)
    cam = cameras[intended[0]]
    lateral = cam.R[0] * rng.uniform(-0.3, 0.3) + cam.R[1] * rng.uniform(-0.2, 0.2)
    # the board spans 30-80 % of the image's width
    d = cam.K[0, 0] * board.size_m[0] / (rng.uniform(0.3, 0.8) * cam.width)
    return cam.centre + d * (cam.R[2] + lateral), cam.centre, (10.0, 50.0)


def board_scene(board: Board, rng: np.random.Generator, n_poses: int = 80,
                size: tuple[int, int] = (1280, 720), pair_fraction: float = 0.25,
                radius_m: float = 3.0) -> BoardScene:
    """4 cameras in the corners of a room and ``n_poses`` board poses.

    The cameras stand ``radius_m`` from the room's centre (a 6 x 6 m room by default); each
    (about 2.2 m high, looking at the room's centre at 1 m) has its own focal length
    (0.75-0.95 of the width), principal point (up to 15 px off the centre) and distortion
    (k1 in -0.3..-0.15, k2, p1, p2). A fraction ``pair_fraction`` of the poses are placed for a
    pair of neighbouring cameras (between them, facing their midpoint, tilted by up to 25
    degrees), the rest for one camera in turn (in front of it, spanning 30-80 % of the image's
    width, tilted by 10-50 degrees). A pose is drawn again until its intended cameras see the
    whole board (20 px inside the image, its face turned to them by at most 65 degrees) and the
    others do not.

    Returns
    -------
    BoardScene
    """
    cameras = _room_cameras(rng, size, radius_m)
    poses, intended = [], []
    n_pairs = round(pair_fraction * n_poses)
    for k in range(n_poses):
        i = k % 4
        wanted = (i, (i + 1) % 4) if k < n_pairs else (i,)
        for _ in range(10000):
            target, towards, tilt = _placement(cameras, wanted, board, rng)
            pose = _facing_pose(board, target, towards, rng, tilt)
            seen = tuple(c for c, cam in enumerate(cameras) if _sees(cam, board, pose, 80.0))
            if seen == tuple(sorted(wanted)) and all(_sees(cameras[c], board, pose)
                                                     for c in wanted):
                break
        else:
            raise RuntimeError(f"no board pose found for cameras {wanted}: board too large")
        poses.append(pose)
        intended.append(wanted)
    order = rng.permutation(n_poses)  # pairs and singles interleaved, as a recording would be
    return BoardScene(cameras, board, np.array(poses)[order], [intended[j] for j in order])
