"""Tests of the pinhole camera model: projection, distortion, inverse projection, validation."""

import cv2
import numpy as np
import pytest

from eetrack.geometry.cameras import Camera

DIST = np.array([-0.21, 0.07, 0.0012, -0.0009, -0.012])


def make_camera(dist=DIST, skew=0.0, seed=0) -> Camera:
    """A 640x480 camera about 4 m from the origin, looking roughly at it."""
    rng = np.random.default_rng(seed)
    K = np.array([[820.0, skew, 318.5], [0.0, 805.0, 241.2], [0.0, 0.0, 1.0]])
    rvec = rng.normal(scale=0.4, size=3)
    R = cv2.Rodrigues(rvec)[0]
    # place the origin 4 m in front of the camera, slightly off-axis
    t = np.array([0.1, -0.05, 4.0])
    return Camera(name="cam0", size=(640, 480), K=K, dist=dist, R=R, t=t)


def points_in_view(cam: Camera, n: int, seed: int = 1, spread=0.5) -> np.ndarray:
    """World points at 3-5 m depth whose normalised coordinates stay within +-spread."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-spread, spread, size=(n, 2))
    z = rng.uniform(3.0, 5.0, size=n)
    xc = np.column_stack([xy * z[:, None], z])
    return (xc - cam.t) @ cam.R  # R^T (x_cam - t)


def test_project_agrees_with_opencv():
    cam = make_camera()
    X = points_in_view(cam, 500)
    ours = cam.project(X)
    ref = cv2.projectPoints(X.reshape(-1, 1, 3), cam.rvec, cam.t, cam.K, cam.dist)[0][:, 0]
    assert ours.shape == (500, 2)
    np.testing.assert_allclose(ours, ref, atol=1e-6, rtol=0)


def test_project_without_distortion_is_pinhole():
    cam = make_camera(dist=np.zeros(5))
    X = points_in_view(cam, 50)
    xc = X @ cam.R.T + cam.t
    hom = xc @ cam.K.T
    np.testing.assert_allclose(cam.project(X), hom[:, :2] / hom[:, 2:], atol=1e-9)


def test_four_coefficient_distortion_is_padded():
    cam = make_camera(dist=DIST[:4])
    assert cam.dist.shape == (5,)
    assert cam.dist[4] == 0.0
    np.testing.assert_array_equal(cam.dist[:4], DIST[:4])


def test_return_depth_is_camera_z():
    cam = make_camera()
    X = points_in_view(cam, 20)
    pix, depth = cam.project(X, return_depth=True)
    assert pix.shape == (20, 2) and depth.shape == (20,)
    np.testing.assert_allclose(depth, (X @ cam.R.T + cam.t)[:, 2], atol=1e-12)
    assert np.all((depth > 3.0 - 1e-9) & (depth < 5.0 + 1e-9))


@pytest.mark.parametrize("skew", [0.0, 3.5])
def test_unproject_round_trip(skew):
    """pixels -> (depth) -> world -> project gives the pixels back."""
    cam = make_camera(skew=skew)
    rng = np.random.default_rng(2)
    pix = np.column_stack([rng.uniform(20, 620, 300), rng.uniform(20, 460, 300)])
    depth = rng.uniform(1.0, 8.0, 300)
    X = cam.unproject(pix, depth)
    assert X.shape == (300, 3)
    back, z = cam.project(X, return_depth=True)
    np.testing.assert_allclose(back, pix, atol=1e-6, rtol=0)
    np.testing.assert_allclose(z, depth, atol=1e-9)


@pytest.mark.parametrize("skew", [0.0, 3.5])
def test_rays_pass_through_pixels(skew):
    cam = make_camera(skew=skew)
    rng = np.random.default_rng(3)
    pix = np.column_stack([rng.uniform(0, 639, 100), rng.uniform(0, 479, 100)])
    rays = cam.rays(pix)
    assert rays.shape == (100, 3)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=-1), 1.0, atol=1e-12)
    for s in (0.5, 3.0, 10.0):
        back, z = cam.project(cam.centre + s * rays, return_depth=True)
        assert np.all(z > 0)
        np.testing.assert_allclose(back, pix, atol=1e-6, rtol=0)


def test_centre_is_minus_rt_t():
    cam = make_camera()
    np.testing.assert_allclose(cam.centre, -cam.R.T @ cam.t, atol=1e-12)
    # the centre maps to the camera origin and every ray starts from it
    np.testing.assert_allclose(cam.world_to_camera(cam.centre), 0.0, atol=1e-12)
    # points on the optical axis in front of the centre project to the principal point
    axis = cam.R[2]  # camera z in world coordinates
    _, z = cam.project(cam.centre + 2.0 * axis, return_depth=True)
    assert z == pytest.approx(2.0, abs=1e-12)
    np.testing.assert_allclose(cam.project(cam.centre + 2.0 * axis), cam.K[:2, 2], atol=1e-9)


def test_look_at_puts_target_at_principal_point():
    eye = np.array([3.0, -2.5, 1.7])
    target = np.array([0.2, 0.4, 1.0])
    cam = Camera.look_at("c", (640, 480), 700.0, eye, target)
    np.testing.assert_allclose(cam.centre, eye, atol=1e-12)
    pix, z = cam.project(target, return_depth=True)
    np.testing.assert_allclose(pix, [319.5, 239.5], atol=1e-9)
    assert z == pytest.approx(np.linalg.norm(target - eye), abs=1e-12)
    # world up points up in the image (smaller v)
    above = cam.project(target + np.array([0.0, 0.0, 0.3]))
    assert above[1] < pix[1] - 10
    assert abs(above[0] - pix[0]) < 1e-6
    np.testing.assert_allclose(np.linalg.det(cam.R), 1.0, atol=1e-12)


def test_batched_shapes():
    cam = make_camera()
    X = points_in_view(cam, 4 * 7).reshape(4, 7, 3)
    pix, z = cam.project(X, return_depth=True)
    assert pix.shape == (4, 7, 2) and z.shape == (4, 7)
    flat = cam.project(X.reshape(-1, 3))
    np.testing.assert_allclose(pix.reshape(-1, 2), flat, atol=1e-12)
    for p in range(4):
        np.testing.assert_allclose(pix[p], cam.project(X[p]), atol=1e-12)
    # a single point (3,) -> (2,)
    assert cam.project(X[0, 0]).shape == (2,)
    # inverse functions keep batch shapes too
    Xb = cam.unproject(pix, z)
    assert Xb.shape == (4, 7, 3)
    np.testing.assert_allclose(Xb, X, atol=1e-6)
    assert cam.rays(pix).shape == (4, 7, 3)
    assert cam.in_image(pix).shape == (4, 7)


def test_in_image():
    cam = make_camera()
    pix = np.array([[0.0, 0.0], [-0.6, 10.0], [639.4, 479.4], [639.6, 5.0], [300.0, 480.0]])
    np.testing.assert_array_equal(cam.in_image(pix), [True, False, True, False, False])
    np.testing.assert_array_equal(cam.in_image(pix, margin=1.0), [False] * 5)


def test_skew_matches_hand_formula():
    skew = 4.2
    cam = make_camera(skew=skew)
    X = points_in_view(cam, 100)
    xc = X @ cam.R.T + cam.t
    x, y = xc[:, 0] / xc[:, 2], xc[:, 1] / xc[:, 2]
    k1, k2, p1, p2, k3 = DIST
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    fx, fy, cx, cy = cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2]
    expected = np.column_stack([fx * xd + skew * yd + cx, fy * yd + cy])
    np.testing.assert_allclose(cam.project(X), expected, atol=1e-9)
    # and the skew really moves the points (relative to a zero-skew camera)
    plain = make_camera(skew=0.0).project(X)
    np.testing.assert_allclose(cam.project(X)[:, 0] - plain[:, 0], skew * yd, atol=1e-9)


def test_from_rvec_and_rvec_round_trip():
    cam = make_camera()
    again = Camera.from_rvec("x", cam.size, cam.K, cam.dist, cam.rvec, cam.t)
    np.testing.assert_allclose(again.R, cam.R, atol=1e-12)


def test_scaled_keeps_pixel_centres_consistent():
    cam = make_camera()
    half = cam.scaled(0.5)
    assert half.size == (320, 240)
    X = points_in_view(cam, 30)
    # pixel u in the full image covers [u - 0.5, u + 0.5]; its centre maps to (u + 0.5) / 2 - 0.5
    np.testing.assert_allclose(half.project(X), (cam.project(X) + 0.5) * 0.5 - 0.5, atol=1e-9)


def test_arrays_are_read_only():
    cam = make_camera()
    for arr in (cam.K, cam.dist, cam.R, cam.t):
        with pytest.raises(ValueError):
            arr[0] = 1.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"R": np.diag([1.0, 1.0, 2.0])}, "R"),
        ({"R": np.diag([1.0, 1.0, -1.0])}, "R"),  # a reflection
        ({"R": np.eye(2)}, "rotation R"),
        ({"K": np.eye(2)}, "matrix K"),
        ({"K": np.array([[800, 0, np.nan], [0, 800, 240], [0, 0, 1]])}, "matrix K"),
        ({"t": [0.0, np.nan, 1.0]}, "t"),
        ({"t": [0.0, 1.0]}, "t"),
        ({"dist": [0.1, 0.2, 0.3]}, "distortion"),
        ({"dist": [0.1, np.inf, 0, 0, 0]}, "distortion"),
        ({"size": (640,)}, "size"),
        ({"size": (0, 480)}, "size"),
    ],
)
def test_invalid_inputs_raise_naming_the_field(kwargs, match):
    args = {"name": "bad", "size": (640, 480), "K": np.diag([800.0, 800.0, 1.0])}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match) as info:
        Camera(**args)
    assert "'bad'" in str(info.value)  # the camera is named too
