"""The PCA joint-position prior, its dynamics (eq. 8), its files and the (r, o, y~) state model."""

import dataclasses

import numpy as np
import pytest

from eetrack.geometry.body import DOF_INDEX, LENGTH_JOINTS, J, forward_kinematics, rot_z
from eetrack.geometry.kinematics import retarget
from eetrack.mocap.joints import resample, split_at_jumps
from eetrack.motion.prior import (
    CLIP_SIGMA,
    MotionPrior,
    PriorError,
    fit_prior,
    load_prior,
    save_prior,
    to_root_frame,
)
from eetrack.synthetic.gait import GaitParameters, walking_poses


def gait(seed, n_frames=240, fps=60.0):
    """World joints (T, 15, 3), body and poses of a procedural walk."""
    rng = np.random.default_rng(seed)
    poses, shape = walking_poses(GaitParameters.random(rng), n_frames, fps, rng)
    return forward_kinematics(poses, shape), shape, poses


@pytest.fixture(scope="module")
def training():
    """Three procedural walks retargeted to one body: (clips, shape)."""
    shape = gait(1)[1]
    return [(gait(s)[0], 60.0) for s in (1, 2, 3)], shape


def local_frames(clips, shape):
    return np.concatenate([to_root_frame(retarget(j, shape))[2] for j, _ in clips])


def mean_joint_error(a, b):
    return float(np.linalg.norm(a - b, axis=-1).mean())


# ---------------------------------------------------------------------------- PCA
def test_encode_decode_round_trip_and_error_decreasing_with_k(training):
    clips, shape = training
    local = local_frames(clips, shape)
    full = fit_prior(clips, shape, components=45)
    np.testing.assert_allclose(full.decode(full.encode(local)), local, atol=1e-9)
    np.testing.assert_allclose(full.components.T @ full.components, np.eye(45), atol=1e-12)
    assert full.explained_variance_total == pytest.approx(1.0, abs=1e-12)
    errors = []
    for K in range(1, 46):
        prior = fit_prior(clips, shape, components=K)
        assert prior.K == K and prior.encode(local).shape == (local.shape[0], K)
        errors.append(mean_joint_error(prior.decode(prior.encode(local)), local))
        np.testing.assert_allclose(prior.explained_variance_ratio,
                                   full.explained_variance_ratio[:K], rtol=1e-9)
    assert np.all(np.diff(errors) <= 1e-12)
    assert errors[5] < 0.5 * errors[0] and errors[5] < 0.03  # K = 6: a few cm at most
    assert np.all(np.diff(full.explained_variance_ratio) <= 1e-15)


def test_fit_prior_rejects_bad_input(training):
    clips, shape = training
    with pytest.raises(ValueError, match="components"):
        fit_prior(clips, shape, components=46)
    with pytest.raises(ValueError, match="frame rates"):
        fit_prior([clips[0], (clips[1][0], 30.0)], shape)
    with pytest.raises(ValueError, match=r"clip 1.*shape"):
        fit_prior([clips[0], (clips[1][0][:, :14], 60.0)], shape)
    with pytest.raises(ValueError, match="at least one clip"):
        fit_prior([], shape)


# ---------------------------------------------------------------------------- dynamics, eq. (8)
def random_walk_clip(shape, n_frames=400, seed=5):
    """A clip whose root follows known increments; the pose has no waist angles, so the root
    frame of the joints is exactly the pose's. Returns joints, heading-frame root increments,
    orientation increments (both of zero sample mean)."""
    _, _, poses = gait(seed, n_frames)
    poses = poses.copy()
    for dof in ("waist_flexion", "waist_bend", "waist_twist"):
        poses[:, DOF_INDEX[dof]] = 0.0
    rng = np.random.default_rng(seed)
    d_o = rng.normal(scale=[0.01, 0.005, 0.03], size=(n_frames - 1, 3))
    d_r = rng.normal(scale=[0.02, 0.004, 0.003], size=(n_frames - 1, 3))
    d_o -= d_o.mean(axis=0)
    d_r -= d_r.mean(axis=0)
    o = np.array([0.0, 0.0, 1.0]) + np.concatenate([np.zeros((1, 3)), np.cumsum(d_o, axis=0)])
    world_step = np.einsum("tij,tj->ti", rot_z(o[:-1, 2]), d_r)
    r = np.array([0.5, -0.2, 1.0]) + np.concatenate([np.zeros((1, 3)), np.cumsum(world_step, 0)])
    poses[:, :3], poses[:, 3:6] = r, o
    return forward_kinematics(poses, shape), d_r, d_o


def test_covariances_equal_those_of_the_increments():
    shape = gait(5)[1]
    joints, d_r, d_o = random_walk_clip(shape)
    prior = fit_prior([(joints, 60.0)], shape, components=6)
    np.testing.assert_allclose(prior.sigma_o, np.cov(d_o.T, bias=True), rtol=1e-6, atol=1e-14)
    np.testing.assert_allclose(prior.sigma_r, np.cov(d_r.T, bias=True), rtol=1e-6, atol=1e-14)
    y = prior.encode(to_root_frame(retarget(joints, shape))[2])
    d_y = np.diff(y, axis=0)
    np.testing.assert_allclose(prior.sigma_y, d_y.T @ d_y / d_y.shape[0], rtol=1e-9)
    # the known generating standard deviations, to sampling error (400 steps: ~4 %)
    np.testing.assert_allclose(np.sqrt(np.diag(prior.sigma_r)), [0.02, 0.004, 0.003], rtol=0.12)


def test_differences_never_cross_clips():
    shape = gait(5)[1]
    a, d_r, _ = random_walk_clip(shape, seed=5)
    b, e_r, _ = random_walk_clip(shape, seed=6)
    far = b + np.array([10.0, -7.0, 0.0])  # a 12 m jump between the clips
    prior = fit_prior([(a, 60.0), (far, 60.0)], shape, components=6)
    both = np.concatenate([d_r, e_r])
    np.testing.assert_allclose(prior.sigma_r, both.T @ both / both.shape[0], rtol=1e-6)


def test_covariances_scale_with_the_frame_rate(training):
    clips, shape = training
    prior = fit_prior(clips, shape)
    for fps, factor in ((30.0, 4.0), (120.0, 0.25), (60.0, 1.0)):
        for got, learned in zip(prior.covariances(fps),
                                (prior.sigma_r, prior.sigma_o, prior.sigma_y), strict=True):
            np.testing.assert_allclose(got, factor * learned, rtol=1e-12)
    # the convention is right for smooth motion: learning at 30 fps doubles the steps
    slow = fit_prior(clips, shape, fps=30.0)
    for a, b in ((slow.sigma_r, prior.sigma_r), (slow.sigma_o, prior.sigma_o)):
        np.testing.assert_allclose(np.sqrt(np.diag(a)), 2 * np.sqrt(np.diag(b)), rtol=0.05)
    np.testing.assert_allclose(slow.sigma_y, prior.covariances(30.0)[2],
                               atol=0.05 * prior.covariances(30.0)[2].max())
    with pytest.raises(ValueError, match="fps"):
        prior.covariances(0.0)


def test_resampled_clips_match_resample(training):
    clips, shape = training
    at_30 = [(resample(j, 60.0, 30.0), 30.0) for j, _ in clips]
    a = fit_prior(clips, shape, fps=30.0)
    b = fit_prior(at_30, shape)
    assert a.fps == b.fps == 30.0 and a.n_frames == b.n_frames
    np.testing.assert_allclose(a.sigma_y, b.sigma_y, rtol=1e-9)


# ---------------------------------------------------------------------------- files
def test_save_load_round_trip(training, tmp_path):
    clips, shape = training
    prior = dataclasses.replace(fit_prior(clips, shape, sources=["a.bvh", "b.bvh"]),
                                limb_dynamics={"sigma_p": np.eye(3) * 1e-4})
    path = tmp_path / "prior.npz"
    save_prior(prior, path)
    loaded = load_prior(path)
    for field in dataclasses.fields(MotionPrior):
        a, b = getattr(prior, field.name), getattr(loaded, field.name)
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
        elif field.name == "limb_dynamics":
            assert a.keys() == b.keys() and np.array_equal(a["sigma_p"], b["sigma_p"])
        else:
            assert a == b, field.name
    no_suffix = tmp_path / "prior"
    save_prior(prior, no_suffix)
    assert no_suffix.is_file() and load_prior(no_suffix).K == prior.K


def test_load_prior_errors(training, tmp_path):
    with pytest.raises(PriorError, match="no such"):
        load_prior(tmp_path / "missing.npz")
    text = tmp_path / "text.npz"
    text.write_text("not a zip")
    with pytest.raises(PriorError, match=r"text\.npz.*not a readable"):
        load_prior(text)
    other = tmp_path / "other.npz"
    np.savez(other, joints=np.zeros((2, 15, 3)))
    with pytest.raises(PriorError, match="not a motion prior: no metadata"):
        load_prior(other)
    clips, shape = training
    good = tmp_path / "good.npz"
    save_prior(fit_prior(clips, shape), good)
    with np.load(good) as data:
        arrays = dict(data)
    broken = tmp_path / "broken.npz"
    np.savez(broken, **{**arrays, "sigma_y": np.eye(5)})
    with pytest.raises(PriorError, match=r"broken\.npz.*sigma_y"):
        load_prior(broken)
    np.savez(broken, **{**arrays, "metadata": np.array("{not json")})
    with pytest.raises(PriorError, match="malformed"):
        load_prior(broken)


# ---------------------------------------------------------------------------- state model
def test_state_model_reproduces_joints_with_the_body_lengths(training):
    clips, shape = training
    frame = retarget(clips[1][0][100], shape)
    exact = fit_prior(clips, shape, components=45).state_model(shape, 60.0)
    x = exact.initial_state(frame)
    assert x.shape == (51,) and exact.D == 51
    np.testing.assert_allclose(exact.joints(x[None])[0], frame, atol=1e-9)
    prior = fit_prior(clips, shape, components=6)
    model = prior.state_model(shape, 60.0)
    x = model.initial_state(frame)
    _, _, local = to_root_frame(frame[None])
    pca_error = mean_joint_error(prior.decode(prior.encode(local)), local)
    assert mean_joint_error(model.joints(x[None])[0], frame) <= 1.5 * pca_error + 1e-3
    np.testing.assert_allclose(x[:3], frame[J["pelvis"]], atol=1e-12)
    # any state gives the body's segment lengths
    states = model.propagate(np.repeat(x[None], 200, axis=0), 5.0, np.random.default_rng(0))
    joints = model.joints(states)
    for name, (a, b) in LENGTH_JOINTS.items():
        np.testing.assert_allclose(np.linalg.norm(joints[:, J[a]] - joints[:, J[b]], axis=-1),
                                   shape.lengths[name], rtol=0, atol=1e-9)
    # another subject: the prior's poses on that subject's lengths
    other = gait(9)[1]
    joints = prior.state_model(other, 60.0).joints(states[:3])
    np.testing.assert_allclose(np.linalg.norm(joints[:, J["l_knee"]] - joints[:, J["l_hip"]],
                                              axis=-1), other.lengths["l_thigh"], atol=1e-9)


def test_propagate_samples_the_learned_covariance(training):
    clips, shape = training
    model = fit_prior(clips, shape).state_model(shape, 60.0)
    x0 = model.initial_state(clips[0][0][30])
    x0[5] = 0.0  # heading along world x: the heading frame is the world's
    P = 100_000
    start = np.repeat(x0[None], P, axis=0)
    np.testing.assert_array_equal(model.propagate(start, 0.0, np.random.default_rng(0)), start)
    step = model.propagate(start, 1.0, np.random.default_rng(1)) - start
    assert np.all(np.abs(start[:, 6:]) < model.upper)  # no clipping at the start pose
    std = np.sqrt(np.diag(model.sigma))
    np.testing.assert_allclose(np.cov(step.T) / np.outer(std, std),
                               model.sigma / np.outer(std, std), atol=0.02)
    np.testing.assert_allclose(step.mean(axis=0) / std, 0.0, atol=0.02)
    half = model.propagate(start, 0.5, np.random.default_rng(2)) - start
    np.testing.assert_allclose(half.std(axis=0), 0.5 * std, rtol=0.03)
    # facing world +y the forward step turns with the heading
    start[:, 5] = np.pi / 2
    turned = model.propagate(start, 1.0, np.random.default_rng(3)) - start
    np.testing.assert_allclose(turned[:, [1, 0]].std(axis=0), std[:2], rtol=0.03)


def test_propagate_keeps_y_near_the_training_distribution(training):
    clips, shape = training
    prior = fit_prior(clips, shape)
    model = prior.state_model(shape, 60.0)
    np.testing.assert_allclose(model.upper, CLIP_SIGMA * prior.coefficient_std)
    x0 = model.initial_state(clips[0][0][0])
    start = np.repeat(x0[None], 5000, axis=0)
    wild = model.propagate(start, 100.0, np.random.default_rng(4))
    assert np.all(wild[:, 6:] <= model.upper + 1e-15) and np.all(wild[:, 6:] >= model.lower)
    assert np.ptp(wild[:, 6:], axis=0).min() > model.upper.min()  # not frozen at the bound
    outside = start.copy()
    outside[:, 6] = 2 * model.upper[0]
    moved = model.propagate(outside, 1.0, np.random.default_rng(5))
    assert np.all(moved[:, 6] <= outside[:, 6]) and moved[:, 6].min() < outside[0, 6]


def test_std_floor_keeps_every_dimension_moving(training):
    clips, shape = training
    prior = fit_prior(clips, shape)
    frozen = dataclasses.replace(prior, sigma_r=np.diag([1e-4, 1e-4, 0.0]),
                                 sigma_o=np.zeros((3, 3)))
    model = frozen.state_model(shape, 60.0)
    std = np.sqrt(np.diag(model.sigma))
    assert std[2] == pytest.approx(0.2 * np.sqrt(2e-4 / 3))  # 20 % of the block's RMS
    np.testing.assert_allclose(std[3:6], np.deg2rad(3.0) / 60.0)  # the absolute minimum
    assert np.all(np.linalg.eigvalsh(model.sigma) > 0)
    # learned values above the floor are kept, correlations included
    learned = prior.state_model(shape, 60.0)
    big = np.sqrt(np.diag(prior.sigma_y)) > 0.2 * np.sqrt(np.mean(np.diag(prior.sigma_y)))
    np.testing.assert_allclose(learned.sigma[6:, 6:][np.ix_(big, big)],
                               prior.sigma_y[np.ix_(big, big)], rtol=1e-12)


def test_split_at_jumps():
    joints = gait(4, n_frames=100)[0]
    jumped = joints.copy()
    jumped[60:] += [3.0, 0.0, 0.0]
    jumped[0] += 1.0  # a lone first frame (a T-pose) is dropped
    pieces = split_at_jumps(jumped, 60.0)
    assert [p.shape[0] for p in pieces] == [59, 40]
    assert len(split_at_jumps(joints, 60.0)) == 1


def test_train_prior_command(shared_data, tmp_path, capsys):
    from eetrack.cli import main

    files = sorted(str(p) for p in (shared_data / "mocap" / "cmu-walks").glob("00[25]_*.bvh"))
    out = tmp_path / "prior.npz"
    assert main(["train-prior", *files, "--out", str(out), "--components", "4"]) == 0
    printed = capsys.readouterr().out
    assert "the 4 components explain" in printed
    prior = load_prior(out)
    assert prior.components.shape == (45, 4)
    assert main(["train-prior", str(tmp_path / "nope.bvh"), "--out", str(out)]) == 2
    assert "nope.bvh" in capsys.readouterr().err
