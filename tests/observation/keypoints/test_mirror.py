"""Tests of the mirrored-view correction: the body's own left/right checks, over a sequence."""

import numpy as np

from eetrack.geometry.body import BodyShape, J, forward_kinematics
from eetrack.geometry.cameras import Camera
from eetrack.observation.keypoints.mirror import label_checks, unmirror_sequence
from eetrack.observation.keypoints.people import triangulate_sequence
from eetrack.observation.keypoints.triangulation import SWAPS, triangulate_joints
from tests.poses import make_pose

SIZE = (1280, 960)


def walk(n_frames=40) -> np.ndarray:
    """(T, 15, 3) joints of a body stepping along +x, knees bent by 15-60 degrees."""
    frames = []
    for t in range(n_frames):
        phase = 2 * np.pi * t / 20
        pose = make_pose(l_hip_flexion=25 * np.sin(phase), r_hip_flexion=-25 * np.sin(phase),
                         l_knee_flexion=37 + 23 * np.cos(phase),
                         r_knee_flexion=37 - 23 * np.cos(phase),
                         l_elbow_flexion=20, r_elbow_flexion=20,
                         l_shoulder_abduction=10, r_shoulder_abduction=10)
        pose[0] = 0.02 * t
        frames.append(forward_kinematics(pose, BodyShape()))
    return np.stack(frames)


def cameras() -> list[Camera]:
    """Two cameras seeing the walk from its left side, one from behind (it sees left and right)."""
    target = (0.4, 0.0, 1.0)
    return [Camera.look_at("side_a", SIZE, 1000.0, (0.0, 5.0, 1.2), target),
            Camera.look_at("side_b", SIZE, 1000.0, (1.0, 5.0, 1.2), target),
            Camera.look_at("behind", SIZE, 1000.0, (-5.0, 0.0, 1.3), target)]


def detections(joints, cams, rng, mirrored=()):
    """(T, C, 1, 15, 2) projections with 1 px noise, the views ``mirrored`` labelled L for R."""
    xy = np.stack([cam.project(joints.reshape(-1, 3)).reshape(*joints.shape[:2], 2)
                   for cam in cams], axis=1)
    xy = xy + rng.normal(scale=1.0, size=xy.shape)
    for c in mirrored:
        xy[:, c] = xy[:, c][:, SWAPS["all"]]
    return xy[:, :, None], np.ones(xy.shape[:3])[:, :, None]


def test_the_checks_are_positive_for_a_body_and_negative_for_its_mirror_images():
    joints = walk()
    checks = label_checks(joints)
    assert checks.shape == (len(joints), 2)
    assert np.all(checks[:, 0] > 0.03) and np.all(checks[:, 1] > 0.9)
    legs = label_checks(joints[:, SWAPS["legs"]])
    arms = label_checks(joints[:, SWAPS["arms"]])
    assert np.all(legs[:, 0] < -0.03) and np.all(arms[:, 1] < -0.9)
    assert np.allclose(arms[:, 0], checks[:, 0])  # the arms' labels do not move the legs' check
    assert np.all(np.isnan(label_checks(np.full((15, 3), np.nan))))


def test_a_mirrored_view_that_reprojection_accepts_is_relabelled():
    rng = np.random.default_rng(3)
    joints, cams = walk(), cameras()
    xy, conf = detections(joints, cams, rng, mirrored=[2])
    per_frame = np.stack([triangulate_joints(xy[t, :, 0], conf[t, :, 0], cams).points
                          for t in range(len(joints))])
    before = 1000 * np.linalg.norm(per_frame - joints, axis=-1).mean()
    assert before > 50.0  # the side views cannot reject the mirrored view's lateral positions
    tri = triangulate_sequence(xy, conf, cams)
    after = 1000 * np.linalg.norm(tri.joints - joints, axis=-1)
    assert after.mean() < 10.0 and after.max() < 40.0
    # the detections handed on to the tracker carry the corrected labels
    assert np.allclose(tri.xy[:, 2], xy[:, 2, 0][:, SWAPS["all"]], equal_nan=True)


def test_views_labelled_right_keep_their_labels():
    rng = np.random.default_rng(4)
    joints, cams = walk(), cameras()
    xy, conf = detections(joints, cams, rng)
    swapped = [triangulate_joints(xy[t, :, 0], conf[t, :, 0], cams).swapped
               for t in range(len(joints))]
    assert unmirror_sequence(xy[:, :, 0], conf[:, :, 0], cams, swapped) == swapped
    tri = triangulate_sequence(xy, conf, cams)
    assert 1000 * np.linalg.norm(tri.joints - joints, axis=-1).mean() < 10.0


def test_every_view_mirrored_is_relabelled_as_a_whole():
    rng = np.random.default_rng(5)
    joints, cams = walk(), cameras()
    xy, conf = detections(joints, cams, rng, mirrored=[0, 1, 2])
    tri = triangulate_sequence(xy, conf, cams)
    assert 1000 * np.linalg.norm(tri.joints - joints, axis=-1).mean() < 10.0


def test_a_mirrored_view_stays_relabelled_through_frames_that_mislead_the_checks(monkeypatch):
    """40 frames whose knees look a little overstretched (what a few centimetres of error do to
    straight legs) and a shoulder hidden in one view: the checks favour the behind view's wrong
    labels there; the 3D jump that a change of labels makes keeps the right ones."""
    import eetrack.observation.keypoints.mirror as mirror

    joints, cams = walk(60), cameras()
    still = np.arange(10, 50)
    pose = make_pose(l_knee_flexion=-8, r_knee_flexion=-8, l_shoulder_abduction=10,
                     r_shoulder_abduction=10)
    for t in still:
        pose[0] = 0.02 * t
        joints[t] = forward_kinematics(pose, BodyShape())
    xy, conf = detections(joints, cams, np.random.default_rng(6), mirrored=[2])
    conf[still, 0, 0, J["l_shoulder"]] = 0.0  # the arms' check needs both shoulders in 3 views

    def error_mm():
        tri = triangulate_sequence(xy, conf, cams)
        return 1000 * np.linalg.norm(tri.joints[still] - joints[still], axis=-1).mean()

    assert error_mm() < 10.0
    monkeypatch.setattr(mirror, "JUMP_COST_PX_PER_M", 0.0)
    assert error_mm() > 30.0  # without the jump's cost the labels follow the misled checks


def test_the_jumps_of_a_long_trial_are_computed_in_chunks_to_the_same_bits(monkeypatch):
    """A long trial of many views has T x M x M steps: chunks bound the memory, not the result."""
    import eetrack.observation.keypoints.mirror as mirror

    rng = np.random.default_rng(7)
    points = rng.normal(size=(120, 16, 15, 3))
    points[rng.random(points.shape[:3]) < 0.2] = np.nan
    joints = np.flatnonzero(SWAPS["legs"] != np.arange(15))
    whole = mirror._jumps(points, joints)
    monkeypatch.setattr(mirror, "JUMP_CHUNK_VALUES", 5000)  # a few frames per chunk
    assert np.array_equal(mirror._jumps(points, joints), whole)
    assert whole.shape == (120, 16, 16) and np.all(whole[0] == 0)
    step = np.linalg.norm(points[4, 3, joints] - points[5, 9, joints], axis=-1)
    assert np.isclose(whole[5, 3, 9], np.nanmean(step) if np.isfinite(step).any() else 0.0)
