"""The procedural gait and the synthetic sequence generator."""

from __future__ import annotations

import numpy as np
import pytest

from eetrack.geometry.body import DOF_INDEX, JOINT_NAMES, J, forward_kinematics, pose_limits
from eetrack.geometry.cameras import Camera
from eetrack.io.sequence import SequenceFolder
from eetrack.synthetic.gait import GaitParameters, walking_poses
from eetrack.synthetic.render import pixel_rays, render_frame, sensor_effects
from eetrack.synthetic.room import room_background
from eetrack.synthetic.sequences import (
    default_cameras,
    synthesize,
    synthesize_from_joints,
    synthesize_once,
)
from eetrack.synthetic.subject import SubjectAppearance, body_ellipsoids

SMALL = (160, 120)


def _walk(seed: int, n_frames: int = 120, fps: float = 60.0, style: str = "walk"):
    rng = np.random.default_rng(seed)
    params = GaitParameters.random(rng).styled(style)
    poses, shape = walking_poses(params, n_frames, fps, rng)
    return params, poses, forward_kinematics(poses, shape)


def _full_circle(seed: int, fps: float = 20.0):
    rng = np.random.default_rng(seed)
    params = GaitParameters.random(rng)
    n_frames = int(np.ceil(2 * np.pi * params.circle_radius_m / params.speed_m_s * fps)) + 1
    poses, shape = walking_poses(params, n_frames, fps, rng)
    return params, forward_kinematics(poses, shape)


# ------------------------------------------------------------------------------------ gait
def test_gait_is_reproducible_per_seed_and_differs_between_seeds():
    _, poses_a, _ = _walk(3)
    _, poses_b, _ = _walk(3)
    _, poses_c, _ = _walk(4)
    np.testing.assert_array_equal(poses_a, poses_b)
    assert np.abs(poses_a - poses_c).max() > 0.05
    assert GaitParameters.random(np.random.default_rng(3)) == GaitParameters.random(
        np.random.default_rng(3))


@pytest.mark.parametrize("seed", [0, 1, 2, 7])
def test_gait_parameters_are_plausible(seed):
    params = GaitParameters.random(np.random.default_rng(seed))
    assert 1.0 <= params.speed_m_s <= 1.5
    assert 1.55 <= params.stature_m <= 1.95
    assert 85 <= params.cadence_steps_per_min <= 135
    assert np.deg2rad(15) <= params.hip_amplitude_rad <= np.deg2rad(32)
    assert params.body_shape().stature_m == pytest.approx(params.stature_m)


@pytest.mark.parametrize("seed", [0, 5])
def test_feet_touch_the_floor_and_the_stance_foot_stays_down(seed):
    params, _, joints = _walk(seed, n_frames=150)
    ankles_z = joints[:, [J["l_ankle"], J["r_ankle"]], 2]
    lower = ankles_z.min(axis=1)
    assert 0.06 <= lower.min() <= 0.10
    # every frame one foot is on the floor: the lower ankle never rises beyond the heel lift
    assert lower.max() <= params.ankle_height_m + 2 * params.heel_lift_m + 0.005
    # and the swing foot clears it
    assert ankles_z.max() - lower.min() > 0.08
    # the head top is about the stature above the floor
    assert joints[:, J["head"], 2].max() == pytest.approx(params.stature_m, abs=0.06)


@pytest.mark.parametrize("seed", [0, 2])
def test_walking_speed_and_circle(seed):
    fps = 60.0
    params, poses, joints = _walk(seed, n_frames=180, fps=fps)
    pelvis = joints[:, J["pelvis"], :2]
    speed = np.linalg.norm(np.diff(pelvis, axis=0), axis=1).sum() / ((len(pelvis) - 1) / fps)
    assert 1.0 <= speed <= 1.5
    assert speed == pytest.approx(params.speed_m_s, rel=0.01)
    radius = np.linalg.norm(pelvis, axis=1)
    np.testing.assert_allclose(radius, params.circle_radius_m, atol=1e-9)
    lo, hi = pose_limits()
    assert np.all(poses >= lo) and np.all(poses <= hi)


def test_walking_direction_is_tangent_and_seed_dependent():
    directions = set()
    for seed in range(8):
        params, _, joints = _walk(seed, n_frames=60)
        pelvis = joints[:, J["pelvis"]]
        hips = joints[:, J["l_hip"]] - joints[:, J["r_hip"]]
        forward = np.cross(hips, [0.0, 0.0, 1.0])  # the left hip is on the left
        velocity = pelvis[-1] - pelvis[0]
        assert velocity @ forward.mean(axis=0) > 0
        directions.add(params.counter_clockwise)
    assert directions == {True, False}


@pytest.mark.parametrize("seed", [0, 3])
def test_gait_styles_change_the_walk_and_keep_its_physics(seed):
    base = GaitParameters.random(np.random.default_rng(seed))
    assert base.styled("walk") == base
    with pytest.raises(ValueError, match="stooped"):
        base.styled("moonwalk")
    hip, knee = DOF_INDEX["l_hip_flexion"], DOF_INDEX["l_knee_flexion"]
    walks, bounce, knees = {}, {}, {}
    for style in ("walk", "stooped", "brisk", "run"):
        params, poses, joints = _walk(seed, style=style)
        lo, hi = pose_limits()
        assert np.all(poses >= lo) and np.all(poses <= hi), style
        lower = joints[:, [J["l_ankle"], J["r_ankle"]], 2].min(axis=1)  # a foot on the floor
        assert lower.max() <= params.ankle_height_m + 2 * params.heel_lift_m + 0.005, style
        pelvis = joints[:, J["pelvis"], :2]
        speed = np.linalg.norm(np.diff(pelvis, axis=0), axis=1).sum() * 60.0 / 119
        walks[style] = (speed, np.degrees(poses[:, hip].mean()), params.cadence_steps_per_min)
        bounce[style] = np.ptp(joints[:, J["pelvis"], 2])
        knees[style] = np.degrees(poses[:, knee].max())
        for cam in default_cameras(3):  # the 50 frames a benchmark renders stay in view
            uv = cam.project(joints[:50].reshape(-1, 3))
            assert np.all((uv >= 0) & (uv < cam.size)), (style, cam.name)
    assert walks["stooped"][0] < 0.75 * walks["walk"][0]  # slower, bent at the hips
    assert walks["stooped"][1] > walks["walk"][1] + 15
    assert walks["brisk"][0] > 1.5 * walks["walk"][0]  # faster, at a higher cadence
    assert walks["brisk"][2] > 1.2 * walks["walk"][2]
    assert walks["run"][0] > 1.8 * walks["walk"][0]  # a jog: fast, high cadence, bouncing
    assert walks["run"][2] > 1.25 * walks["walk"][2]
    assert bounce["run"] > max(0.06, bounce["walk"] + 0.02)
    assert knees["run"] > 95 and knees["run"] > knees["walk"] + 30


# --------------------------------------------------------------------------------- cameras
def test_default_cameras_layout():
    cams = default_cameras(3)
    assert [c.name for c in cams] == ["C1", "C2", "C3"]
    azimuths = []
    for cam in cams:
        distance = np.linalg.norm(cam.centre[:2])
        assert 4.0 <= distance <= 5.0 + 1e-9 and 1.3 <= cam.centre[2] <= 1.7
        assert cam.focal_px == pytest.approx(760.0)
        # looking at the capture volume: the origin at 0.85 m projects near the image centre
        u, v = cam.project(np.array([0.0, 0.0, 0.85]))
        assert abs(u - 319.5) < 1 and abs(v - 239.5) < 1
        azimuths.append(np.degrees(np.arctan2(cam.centre[1], cam.centre[0])) % 360)
    gaps = np.diff(np.sort(azimuths))
    assert gaps.sum() == pytest.approx(270.0, abs=1.0)
    assert np.allclose(default_cameras(4)[0].dist, 0.0)
    distorted = default_cameras(4, distortion=True, size=SMALL)
    assert len(distorted) == 4 and distorted[0].dist[0] < -0.2
    assert distorted[0].focal_px == pytest.approx(190.0)


@pytest.mark.parametrize("n_cameras,distortion", [(3, False), (4, True)])
def test_whole_body_stays_inside_every_image_over_the_circle(n_cameras, distortion):
    cams = default_cameras(n_cameras, distortion=distortion)
    for seed in (0, 1, 2):
        params, joints = _full_circle(seed)
        subject = SubjectAppearance.random(np.random.default_rng(seed), params.stature_m)
        points = [joints.reshape(-1, 3)]
        for t in range(0, len(joints), 3):  # extreme points of every ellipsoid along the axes
            ell = body_ellipsoids(joints[t], subject)
            A = np.einsum("eij,ej,ekj->eik", ell.frames, ell.radii ** 2, ell.frames)
            reach = np.sqrt(np.diagonal(A, axis1=1, axis2=2))  # (E, 3)
            for axis in range(3):
                for sign in (-1, 1):
                    offset = np.zeros_like(ell.centres)
                    offset[:, axis] = sign * reach[:, axis]
                    points.append(ell.centres + offset)
        points = np.concatenate(points)
        for cam in cams:
            pix, depth = cam.project(points, return_depth=True)
            assert np.all(depth > 2.0)
            assert np.all(cam.in_image(pix, margin=0.03 * cam.height)), (seed, cam.name)


# ------------------------------------------------------------------------------- rendering
@pytest.fixture(scope="module")
def scene():
    cams = default_cameras(3, size=SMALL)
    rays = [pixel_rays(c) for c in cams]
    backgrounds = [room_background(c, np.random.default_rng(11), r) for c, r in zip(
        cams, rays, strict=True)]
    params, _, joints = _walk(1, n_frames=40)
    subject = SubjectAppearance.random(np.random.default_rng(1), params.stature_m)
    return cams, rays, backgrounds, joints, subject


def _silhouette(image, background):
    return np.any(image != background, axis=-1)


def _body_near(mask, pixel, radius_px=1):
    u, v = np.round(pixel).astype(int)
    h, w = mask.shape
    return mask[max(v - radius_px, 0):min(v + radius_px + 1, h),
                max(u - radius_px, 0):min(u + radius_px + 1, w)].any()


def test_silhouette_covers_the_joints_and_has_a_plausible_area(scene):
    cams, rays, backgrounds, joints, subject = scene
    for t in (0, 25):
        for cam, r, bg in zip(cams, rays, backgrounds, strict=True):
            image = render_frame(joints[t], cam, subject, bg, r)
            assert image.shape == (120, 160, 3) and image.dtype == np.uint8
            mask = _silhouette(image, bg)
            pix = cam.project(joints[t])
            for name, p in zip(JOINT_NAMES, pix, strict=True):
                assert _body_near(mask, p), (cam.name, t, name)
            height_px = pix[:, 1].max() - pix[:, 1].min()
            area = mask.sum() / height_px ** 2
            assert 0.06 < area < 0.4, (cam.name, t, area)


def test_silhouette_is_not_a_cone_model(scene):
    """Feet reach below and in front of the ankles, hands beyond the wrists."""
    cams, rays, backgrounds, joints, subject = scene
    pelvis_fwd = np.cross(joints[:, J["l_hip"]] - joints[:, J["r_hip"]], [0.0, 0.0, 1.0])
    for t in (5, 30):
        forward = pelvis_fwd[t] / np.linalg.norm(pelvis_fwd[t])
        for cam, r, bg in zip(cams, rays, backgrounds, strict=True):
            mask = _silhouette(render_frame(joints[t], cam, subject, bg, r), bg)
            for side in ("l", "r"):
                ankle = joints[t, J[f"{side}_ankle"]]
                toe = ankle + 0.1 * forward - np.array([0.0, 0.0, 0.06])
                assert _body_near(mask, cam.project(ankle - [0.0, 0.0, 0.06]), 0)
                assert _body_near(mask, cam.project(toe), 0)
                wrist, elbow = joints[t, J[f"{side}_wrist"]], joints[t, J[f"{side}_elbow"]]
                hand = wrist + 0.08 * (wrist - elbow) / np.linalg.norm(wrist - elbow)
                assert _body_near(mask, cam.project(hand), 1), (cam.name, t, side)


def test_rendering_is_deterministic_and_appearance_is_seeded(scene):
    cams, rays, backgrounds, joints, subject = scene
    a = render_frame(joints[3], cams[0], subject, backgrounds[0], rays[0])
    b = render_frame(joints[3], cams[0], subject, backgrounds[0])
    np.testing.assert_array_equal(a, b)
    other = SubjectAppearance.random(np.random.default_rng(2), subject.stature_m)
    assert other != subject
    c = render_frame(joints[3], cams[0], other, backgrounds[0], rays[0])
    assert np.abs(c.astype(int) - a.astype(int)).max() > 30
    with pytest.raises(ValueError, match="background"):
        render_frame(joints[3], cams[0], subject, backgrounds[0][:-1], rays[0])


def test_texture_moves_with_the_body(scene):
    """Translating the body and the camera together leaves the image of the body unchanged."""
    cams, rays, backgrounds, joints, subject = scene
    cam = cams[0]
    shift = np.array([0.3, -0.2, 0.0])
    moved = Camera(cam.name, cam.size, cam.K, cam.dist, cam.R, cam.t - cam.R @ shift)
    a = render_frame(joints[0], cam, subject, backgrounds[0], rays[0])
    b = render_frame(joints[0] + shift, moved, subject, backgrounds[0], pixel_rays(moved))
    mask = _silhouette(a, backgrounds[0])
    assert mask.sum() > 200
    diff = np.abs(a.astype(int) - b.astype(int))[mask]
    assert np.median(diff) <= 1


def test_room_is_the_same_room_in_every_camera(scene):
    cams, rays, backgrounds, _, _ = scene
    np.testing.assert_array_equal(backgrounds[0], room_background(
        cams[0], np.random.default_rng(11), rays[0]))
    assert not np.array_equal(backgrounds[0], room_background(
        cams[0], np.random.default_rng(12), rays[0]))
    # floor points seen by two cameras have the same colour in both
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(-2.5, 2.5, (400, 2)), np.zeros(400)])
    pixels = [np.round(cam.project(points)).astype(int) for cam in cams[:2]]
    seen = cams[0].in_image(pixels[0], margin=1) & cams[1].in_image(pixels[1], margin=1)
    assert seen.sum() > 50
    colours = [bg[p[seen, 1], p[seen, 0]].astype(float) for bg, p in zip(
        backgrounds, pixels, strict=False)]
    assert np.median(np.abs(colours[0] - colours[1])) < 12
    other = np.roll(colours[1], 1, axis=0)  # the same test fails for unrelated points
    assert np.median(np.abs(colours[0] - other)) > np.median(np.abs(colours[0] - colours[1]))
    assert backgrounds[0].std() > 20  # textured, not flat


def test_sensor_effects_noise_level_and_seeding():
    flat = np.full((120, 160, 3), 128, np.uint8)
    a = sensor_effects(flat, np.random.default_rng(0))
    b = sensor_effects(flat, np.random.default_rng(0))
    np.testing.assert_array_equal(a, b)
    assert 2.5 < a.astype(float).std() < 3.5
    assert not np.array_equal(a, sensor_effects(flat, np.random.default_rng(1)))


# ------------------------------------------------------------------------------- sequences
def test_synthesize_writes_a_reproducible_sequence(tmp_path):
    path = synthesize(tmp_path / "a", n_frames=3, n_cameras=2, seed=4, size=SMALL)
    again = synthesize(tmp_path / "b", n_frames=3, n_cameras=2, seed=4, size=SMALL)
    params, _, joints = _walk(4, n_frames=3)
    with SequenceFolder.open(path) as seq, SequenceFolder.open(again) as seq2:
        assert seq.camera_names == ["C1", "C2"] and seq.n_frames == 3
        assert seq.fps == 60.0
        assert seq.body == {"stature_m": pytest.approx(params.stature_m, abs=1e-4)}
        np.testing.assert_allclose(seq.groundtruth.joints, joints, atol=1e-12)
        assert seq.groundtruth.valid.all()
        cams = default_cameras(2, size=SMALL)
        for cam, got in zip(cams, seq.cameras, strict=True):
            np.testing.assert_allclose(got.K, cam.K)
            np.testing.assert_allclose(got.centre, cam.centre, atol=1e-9)
        for t in range(3):
            for c in (0, 1):
                np.testing.assert_array_equal(seq.image(t, c), seq2.image(t, c))
        # the frames differ over time (motion and noise) and show the subject at the joints
        assert not np.array_equal(seq.image(0, 0), seq.image(2, 0))


def test_synthesize_from_joints_checks_its_input(tmp_path):
    cams = default_cameras(1, size=SMALL)
    with pytest.raises(ValueError, match=r"\(T, 15, 3\)"):
        synthesize_from_joints(tmp_path / "x", np.zeros((4, 14, 3)), 60.0, cams, seed=0)
    joints = np.full((2, 15, 3), np.nan)
    with pytest.raises(ValueError, match="non-finite"):
        synthesize_from_joints(tmp_path / "y", joints, 60.0, cams, seed=0)
    with pytest.raises(ValueError, match="camera"):
        synthesize_from_joints(tmp_path / "z", _walk(0, 2)[2], 60.0, [], seed=0)


def test_centre_walk_moves_a_straight_walk_into_the_capture_volume():
    from eetrack.synthetic.sequences import centre_walk

    t = np.arange(300) / 60.0
    joints = np.zeros((300, 15, 3))
    joints[:, :, 0] = 5.0 + 1.4 * t[:, None]  # 4.2 m along x, starting 5 m away
    joints[:, :, 2] = 1.0
    joints[150, :, 0] += 3.0  # a one-frame glitch splits the clip; the longer piece is kept
    walk = centre_walk(joints, 60.0, radius_m=1.3)
    pelvis = walk[:, 0, :2]
    assert np.all(np.linalg.norm(pelvis, axis=1) <= 1.3 + 1e-9)
    assert 1.3 * 2 - 0.05 < np.ptp(pelvis[:, 0]) <= 2.6 + 1e-9
    np.testing.assert_allclose(np.diff(walk[:, 0, 0]), 1.4 / 60.0)  # contiguous frames
    with pytest.raises(ValueError, match="never comes within"):
        centre_walk(joints[:2] + np.array([0.0, 0.0, 0.0]), 60.0, radius_m=0.0)


def test_synth_renders_a_gait_style(tmp_path):
    from eetrack.cli import main

    trunks = {}
    for style in ("walk", "stooped"):
        out = tmp_path / style
        assert main(["synth", "--out", str(out), "--frames", "3", "--size", "64x48",
                     "--style", style]) == 0
        with SequenceFolder.open(out) as seq:
            joints = seq.groundtruth.joints
        trunk = joints[:, J["thorax"]] - joints[:, J["pelvis"]]
        trunks[style] = np.degrees(np.arccos(trunk[:, 2] / np.linalg.norm(trunk, axis=-1)))
    assert trunks["stooped"].mean() > trunks["walk"].mean() + 10  # the trunk leans forward


def test_synth_from_bvh_renders_real_mocap(shared_data, tmp_path):
    from eetrack.cli import main

    bvh = shared_data / "mocap" / "cmu-walks" / "002_01.bvh"
    out = tmp_path / "bvh_seq"
    assert main(["synth", "--motion", str(bvh), "--out", str(out), "--frames", "6",
                 "--size", "160x120"]) == 0
    with SequenceFolder.open(out) as seq:
        gt = seq.groundtruth
        assert seq.n_frames == 6 and gt.valid.all()
        assert 1.5 < gt.joints[:, 14, 2].max() < 2.1  # head top of an adult
        for cam in seq.cameras:
            assert cam.in_image(cam.project(gt.joints[0])).all(), cam.name


def test_synthesize_once_renders_a_sequence_only_where_it_is_missing(tmp_path):
    path = synthesize_once(tmp_path / "walk", n_frames=2, n_cameras=2, seed=4, size=SMALL)
    truth = path / "groundtruth.npz"
    stamp = truth.stat().st_mtime_ns
    reference = synthesize(tmp_path / "ref", n_frames=2, n_cameras=2, seed=4, size=SMALL)
    with SequenceFolder.open(path) as a, SequenceFolder.open(reference) as b:
        assert np.array_equal(a.groundtruth.joints, b.groundtruth.joints)
        assert np.array_equal(a.image(1, 0), b.image(1, 0))
    # a second call (even with other options) leaves the rendered sequence as it was
    assert synthesize_once(path, n_frames=5, n_cameras=2, seed=9, size=SMALL) == path
    assert truth.stat().st_mtime_ns == stamp
