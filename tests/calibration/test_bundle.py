"""The bundle adjustment against synthetic truth, and its Jacobian pattern against a dense one."""

import numpy as np
import pytest

from eetrack.calibration.bundle import (
    INTRINSICS,
    BundleProblem,
    PointObservations,
    PoseObservations,
    bundle_adjust,
    pose_matrices,
)
from eetrack.geometry.cameras import Camera


def _cameras(n=4, dist=(-0.2, 0.05, 0.001, -0.001, 0.0)):
    """``n`` cameras on a circle of radius 3 m at 1.5 m height looking at the origin."""
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n + 0.3
        cam = Camera.look_at(f"cam{i}", (640, 480), 500.0 + 20 * i,
                             [3 * np.cos(a), 3 * np.sin(a), 1.5], [0, 0, 0.8], dist=dist)
        K = cam.K.copy()
        K[0, 2] += 5 * i
        K[1, 1] *= 1.001
        cams.append(Camera(cam.name, cam.size, K, cam.dist, cam.R, cam.t))
    return cams


def _perturb(cam: Camera, rng, rot=0.02, trans=0.05, focal=0.03, centre=5.0) -> Camera:
    K = cam.K.copy()
    K[:2, :2] *= 1 + focal * rng.standard_normal()
    K[:2, 2] += centre * rng.standard_normal(2)
    dist = cam.dist.copy()
    dist[:4] += [0.03, 0.01, 0.0005, 0.0005] * rng.standard_normal(4)
    return Camera.from_rvec(cam.name, cam.size, K, dist, cam.rvec + rot * rng.standard_normal(3),
                            cam.t + trans * rng.standard_normal(3))


def _point_problem(rng, n_points=60, noise=0.0):
    cams = _cameras()
    points = rng.uniform([-0.8, -0.8, 0.2], [0.8, 0.8, 1.6], (n_points, 3))
    cam_idx, pt_idx, pix = [], [], []
    for c, cam in enumerate(cams):
        uv = cam.project(points)
        ok = cam.in_image(uv)
        cam_idx += [c] * int(ok.sum())
        pt_idx += list(np.flatnonzero(ok))
        pix.append(uv[ok])
    pix = np.concatenate(pix) + noise * rng.standard_normal((len(cam_idx), 2))
    return cams, points, PointObservations(np.array(cam_idx), np.array(pt_idx), pix)


def _board_problem(rng, n_poses=12):
    """A 5x4 grid of 5 cm squares in ``n_poses`` poses near the origin, seen by all cameras."""
    cams = _cameras()
    g = np.stack(np.meshgrid(np.arange(5), np.arange(4)), -1).reshape(-1, 2) * 0.05
    local = np.concatenate([g, np.zeros((len(g), 1))], axis=1)
    poses = np.concatenate([rng.normal(0, 0.6, (n_poses, 3)),
                            rng.uniform([-0.3, -0.3, 0.6], [0.3, 0.3, 1.2], (n_poses, 3))], 1)
    R, t = pose_matrices(poses)
    cam_idx, pose_idx, loc_idx, pix = [], [], [], []
    for c, cam in enumerate(cams):
        for b in range(n_poses):
            uv = cam.project(local @ R[b].T + t[b])
            cam_idx += [c] * len(local)
            pose_idx += [b] * len(local)
            loc_idx += list(range(len(local)))
            pix.append(uv)
    obs = PoseObservations(np.array(cam_idx), np.array(pose_idx), np.array(loc_idx),
                           np.concatenate(pix))
    return cams, poses, local, obs


def test_free_points_converge_back_to_the_truth():
    rng = np.random.default_rng(0)
    cams, points, obs = _point_problem(rng)
    start = [cams[0], cams[1]] + [_perturb(c, rng, focal=0, centre=0) for c in cams[2:]]
    start = [Camera(c.name, c.size, c.K, cams[i].dist, c.R, c.t) for i, c in enumerate(start)]
    noisy_points = points + rng.normal(0, 0.03, points.shape)
    # cameras 0 and 1 fixed: the gauge and the scale
    res = bundle_adjust(start, points=noisy_points, point_obs=obs, fixed_cameras=(0, 1))
    assert res.success
    assert res.rms < 1e-4
    assert np.abs(res.points - points).max() < 1e-5
    for got, true in zip(res.cameras, cams, strict=True):
        assert np.abs(got.centre - true.centre).max() < 1e-5
    assert set(res.rms_camera) == {c.name for c in cams}
    assert res.pose_residuals.shape == (0, 2) and res.point_residuals.shape == (len(obs.pixels), 2)


def test_board_poses_and_intrinsics_converge_back_to_the_truth():
    rng = np.random.default_rng(1)
    cams, poses, local, obs = _board_problem(rng)
    start = [_perturb(c, rng) for c in cams]
    start_poses = poses.copy()  # pose 0 exact: it fixes the world; the rest perturbed
    start_poses[1:] += np.concatenate([rng.normal(0, 0.02, (len(poses) - 1, 3)),
                                       rng.normal(0, 0.02, (len(poses) - 1, 3))], 1)
    res = bundle_adjust(start, poses=start_poses, local_points=local, pose_obs=obs,
                        refine_intrinsics=INTRINSICS, fixed_cameras=(), fixed_poses=(0,))
    assert res.rms < 1e-4
    for got, true in zip(res.cameras, cams, strict=True):
        assert np.abs(got.K - true.K).max() < 1e-3
        assert np.abs(got.dist - true.dist).max() < 1e-5
        assert np.abs(got.centre - true.centre).max() < 1e-5
        assert np.abs(got.R - true.R).max() < 1e-6
    assert np.abs(res.poses - poses).max() < 1e-6
    pairs = {(a.name, b.name) for i, a in enumerate(cams) for b in cams[i + 1:]}
    assert set(res.rms_pair) == pairs


def test_robust_loss_resists_outliers_and_rms_names_the_camera():
    rng = np.random.default_rng(2)
    cams, points, clean = _point_problem(rng, noise=0.1)
    pix = clean.pixels.copy()
    bad = np.flatnonzero(clean.camera == 3)[:3]
    pix[bad] += 40.0  # three gross mismatches in camera 3
    obs = PointObservations(clean.camera, clean.point, pix)
    start = [_perturb(c, rng, focal=0, centre=0) if i > 1 else c for i, c in enumerate(cams)]

    def error(o, loss):
        res = bundle_adjust(start, points=points, point_obs=o, fixed_cameras=(0, 1), loss=loss)
        return res, np.abs(res.cameras[3].centre - cams[3].centre).max()

    _, noise_only = error(clean, "linear")  # what 0.1 px of noise leaves
    _, plain = error(obs, "linear")
    res, robust = error(obs, "soft_l1")
    _, cauchy = error(obs, "cauchy")
    assert plain > 8 * noise_only
    assert robust < 2 * noise_only and cauchy < 1.1 * noise_only
    assert max(res.rms_camera, key=res.rms_camera.get) == "cam3"
    assert np.all(np.linalg.norm(res.point_residuals[bad], axis=1) > 30)


def test_sparsity_covers_the_dense_finite_difference_jacobian():
    """On a tiny problem, every non-zero of a dense finite-difference Jacobian is in the pattern,
    and the pattern is not denser than the true dependencies."""
    rng = np.random.default_rng(3)
    cams, points, pobs = _point_problem(rng, n_points=4)
    _, poses, local, bobs = _board_problem(rng, n_poses=2)
    keep = (bobs.local >= 1) & (bobs.local < 4)  # local point 0 is the origin: no rotation
    bobs = PoseObservations(*(getattr(bobs, f)[keep] for f in ("camera", "pose", "local",
                                                               "pixels")))
    mask = np.zeros((len(cams), len(INTRINSICS)), bool)
    mask[1, [0, 3]] = mask[2, :] = True
    problem = BundleProblem(cams, points=points, point_obs=pobs, poses=poses,
                            local_points=local, pose_obs=bobs, refine_intrinsics=mask,
                            fixed_cameras=(0,), fixed_poses=(1,))
    x0 = problem.x0
    assert problem.n_params == 3 * 6 + 9 + 4 * 3 + 6
    h = 1e-6
    dense = np.stack([(problem.residuals(x0 + h * e) - problem.residuals(x0 - h * e)) / (2 * h)
                      for e in np.eye(len(x0))], axis=1)
    pattern = problem.sparsity().toarray() > 0
    assert not np.any((np.abs(dense) > 1e-9) & ~pattern)
    # every pattern entry is a true dependency of the observation's u or v
    obs_dep = (np.abs(dense[0::2]) + np.abs(dense[1::2])) > 0
    assert np.array_equal(obs_dep, pattern[0::2]) and np.array_equal(pattern[0::2], pattern[1::2])


def test_unpack_of_x0_gives_back_the_start():
    rng = np.random.default_rng(4)
    cams, poses, local, obs = _board_problem(rng, n_poses=3)
    problem = BundleProblem(cams, poses=poses, local_points=local, pose_obs=obs,
                            refine_intrinsics=("f", "k1"))
    got, _, got_poses = problem.unpack(problem.x0)
    for a, b in zip(got, cams, strict=True):
        np.testing.assert_allclose(a.K, b.K)
        np.testing.assert_allclose(a.R, b.R, atol=1e-12)
    np.testing.assert_array_equal(got_poses, poses)
    assert np.allclose(problem.residuals(problem.x0), 0, atol=1e-9)


def test_bad_arguments_are_refused():
    cams = _cameras(2)
    with pytest.raises(ValueError, match="unknown names"):
        BundleProblem(cams, refine_intrinsics=("focal",))
    obs = PointObservations(np.array([0, 2]), np.array([0, 0]), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="camera index out of range"):
        BundleProblem(cams, points=np.zeros((1, 3)), point_obs=obs)
