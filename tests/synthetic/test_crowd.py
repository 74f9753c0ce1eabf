"""Renders of several people: the z-buffer over bodies, crossing paths, per-person truth."""

import numpy as np
import pytest

from eetrack.datasets.people_truth import PEOPLE_TRUTH_FILE, PeopleTruth
from eetrack.geometry.body import JOINT_NAMES, forward_kinematics
from eetrack.io.sequence import SequenceError, SequenceFolder
from eetrack.synthetic.crowd import crossing_walks, synthesize_people
from eetrack.synthetic.gait import GaitParameters, walking_poses
from eetrack.synthetic.render import pixel_rays, render_frame, render_people
from eetrack.synthetic.sequences import default_cameras
from eetrack.synthetic.subject import SubjectAppearance

PELVIS = JOINT_NAMES.index("pelvis")


def _walks(n, frames, seed):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        poses, shape = walking_poses(GaitParameters.random(rng), frames, 60.0, rng)
        out.append(forward_kinematics(poses, shape))
    return out


def test_one_person_renders_as_render_frame_and_the_nearer_person_hides_the_farther():
    camera = default_cameras(1, size=(160, 120))[0]
    rays = pixel_rays(camera)
    rng = np.random.default_rng(0)
    a, b = SubjectAppearance.random(rng), SubjectAppearance.random(rng)
    background = np.full((120, 160, 3), 90, np.uint8)
    walk = _walks(1, 1, 1)[0][0]
    walk = walk - np.array([*walk[PELVIS, :2], 0.0])
    towards = camera.centre[:2] / np.linalg.norm(camera.centre[:2])
    near = walk + np.array([*(0.8 * towards), 0.0])
    far = walk - np.array([*(0.8 * towards), 0.0])
    np.testing.assert_array_equal(render_people([near], camera, [a], background, rays),
                                  render_frame(near, camera, a, background, rays))
    both = render_people([near, far], camera, [a, b], background, rays)
    np.testing.assert_array_equal(both, render_people([far, near], camera, [b, a], background,
                                                      rays))  # the order does not matter
    alone_near = render_frame(near, camera, a, background, rays)
    covered = np.any(alone_near != background, axis=-1)
    np.testing.assert_array_equal(both[covered], alone_near[covered])  # the farther is hidden
    assert np.any(both[~covered] != background[~covered])  # but seen beside the nearer
    gone = render_people([np.full((15, 3), np.nan)], camera, [a], background, rays)
    np.testing.assert_array_equal(gone, background)


def test_the_first_two_pass_each_other_at_the_middle_frame():
    people = crossing_walks(_walks(3, 120, 2), 40, separation_m=1.0)
    assert people.shape == (3, 40, 15, 3)
    middle = people[:, 20, PELVIS, :2]
    assert np.linalg.norm(middle[0] - middle[1]) == pytest.approx(1.0, abs=1e-9)
    heading = people[:, 25, PELVIS, :2] - people[:, 15, PELVIS, :2]
    assert np.dot(heading[0], heading[1]) < 0  # opposite directions
    assert abs(np.dot(heading[0], heading[2])) < 0.3 * np.linalg.norm(heading[0]) * \
        np.linalg.norm(heading[2])  # the third crosses their lines
    short = crossing_walks([_walks(1, 20, 3)[0]], 40)
    assert np.isnan(short[0, 0]).all() and np.isfinite(short[0, 20]).all()


def test_a_render_of_two_people_holds_their_truth_and_each_alone(tmp_path):
    people = crossing_walks(_walks(2, 60, 4), 3)
    cameras = default_cameras(2, size=(96, 72))
    path = synthesize_people(tmp_path / "two", people, 60.0, cameras, seed=5)
    truth = PeopleTruth.load(path / PEOPLE_TRUTH_FILE)
    np.testing.assert_allclose(truth.joints, people, atol=1e-9)
    assert truth.person_ids.tolist() == [0, 1]
    alone = synthesize_people(tmp_path / "one", people, 60.0, cameras, seed=5, alone=1)
    with SequenceFolder.open(alone) as one, SequenceFolder.open(path) as two:
        np.testing.assert_allclose(one.groundtruth.joints, people[1], atol=1e-9)
        assert two.groundtruth is None
        assert not np.array_equal(one.image(1, 0), two.image(1, 0))
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(SequenceError, match=r"bad\.npz"):
        PeopleTruth.load(tmp_path / "bad.npz")
    with pytest.raises(ValueError, match="person_ids"):
        PeopleTruth(people, person_ids=[3, 3])
