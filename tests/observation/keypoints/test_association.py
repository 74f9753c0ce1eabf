"""The association of several people across views and over time, on simulated detections."""

import numpy as np
import pytest

from eetrack.geometry.body import JOINT_NAMES
from eetrack.observation.keypoints.association import PLACE, AssociationConfig, PeopleAssociation
from eetrack.synthetic.crowd import crossing_walks
from eetrack.synthetic.sequences import default_cameras
from tests.poses import random_walks

PELVIS = JOINT_NAMES.index("pelvis")


def _detections(people, cameras, rng, noise_px=1.5):
    """Per frame (C, M, 15, 2) detections in shuffled order; the farther of two people whose
    pelvises project within 60 px of each other is not detected (hidden)."""
    P, T = people.shape[:2]
    C = len(cameras)
    out_xy = np.full((T, C, P, 15, 2), np.nan)
    out_conf = np.zeros((T, C, P, 15))
    owner = np.full((T, C, P), -1)
    for t in range(T):
        for c, cam in enumerate(cameras):
            shown = [p for p in range(P) if np.isfinite(people[p, t]).all()]
            pix = {p: cam.project(people[p, t], return_depth=True) for p in shown}
            hidden = {q for p in shown for q in shown if p != q
                      and np.linalg.norm(pix[p][0][PELVIS] - pix[q][0][PELVIS]) < 60
                      and pix[q][1][PELVIS] > pix[p][1][PELVIS]}
            seen = [p for p in shown if p not in hidden]
            for m, p in enumerate(rng.permutation(seen)):
                out_xy[t, c, m] = pix[p][0] + rng.normal(0, noise_px, (15, 2))
                out_conf[t, c, m] = 0.9
                owner[t, c, m] = p
    return out_xy, out_conf, owner


def _run(people, cameras, seed, config=None):
    xy, conf, owner = _detections(people, cameras, np.random.default_rng(seed))
    association = PeopleAssociation(cameras, config)
    for t in range(len(xy)):
        association.step(t, xy[t], conf[t])
    return association, owner


@pytest.mark.parametrize(("n_people", "seed"), [(2, 3), (3, 4)])
def test_crossing_people_keep_their_identities(n_people, seed):
    cameras = default_cameras(4)
    people = crossing_walks(random_walks(n_people, 60, seed), 60)
    association, owner = _run(people, cameras, seed)
    assert len(association.people) == n_people
    matched = []
    for person in association.people:
        trunk = {t: np.linalg.norm(people[:, t, PLACE].mean(axis=1) - place, axis=1)
                 for t, place in person.places.items()}
        nearest = {int(np.argmin(d)) for d in trunk.values()}
        assert len(nearest) == 1  # the same true person in every frame: no identity switch
        truth = nearest.pop()
        assert max(d[truth] for d in trunk.values()) < 0.1
        matched.append(truth)
        taken = [int(owner[t, c, m]) for t, views in person.detections.items()
                 for c, m in enumerate(views) if m >= 0]
        # another person's detection only where the two stand on one line with the camera
        assert np.mean(np.array(taken) == truth) > 0.95
        assert person.first_frame <= 10 and person.last_frame == 59
    assert sorted(matched) == list(range(n_people))


def test_a_person_entering_late_starts_late_and_one_seen_by_one_camera_never():
    cameras = default_cameras(4)
    people = crossing_walks(random_walks(2, 60, 5), 60)
    people[1, :40] = np.nan  # enters at frame 40
    association, _ = _run(people, cameras, 5)
    assert [p.first_frame for p in association.people] == [0, 40]
    alone = crossing_walks(random_walks(1, 30, 6), 30)
    xy, conf, _ = _detections(alone, cameras, np.random.default_rng(6))
    xy[:, 1:], conf[:, 1:] = np.nan, 0.0  # only the first camera sees them
    association = PeopleAssociation(cameras)
    for t in range(30):
        association.step(t, xy[t], conf[t])
    assert association.people == []
    assert association.unexplained == {t: 1 for t in range(30)}


def test_nobody_and_a_person_who_leaves():
    cameras = default_cameras(3)
    association = PeopleAssociation(cameras, AssociationConfig(lost_frames=2))
    for t in range(5):
        association.step(t, np.full((3, 0, 15, 2), np.nan), np.zeros((3, 0, 15)))
    assert association.people == [] and association.unexplained == {}
    people = crossing_walks(random_walks(1, 30, 7), 30)
    people[0, 20:] = np.nan
    association, _ = _run(people, cameras, 7, AssociationConfig(lost_frames=2))
    assert len(association.people) == 1 and association.people[0].last_frame == 19
    assert association.active == []


def test_simulated_detections_hide_the_person_behind():
    from eetrack.synthetic.detections import simulated_people_keypoints
    from eetrack.synthetic.sequences import default_cameras as cams

    camera = cams(1)[0]
    direction = camera.centre / np.linalg.norm(camera.centre)
    walks = random_walks(1, 5, 8)[0][:5]
    centre = walks[:, PELVIS].mean(axis=0) * np.array([1, 1, 0])
    near = walks - centre + np.array([*(direction[:2] * 1.0), 0.0])
    far = walks - centre - np.array([*(direction[:2] * 1.0), 0.0])  # straight behind it
    keypoints = simulated_people_keypoints(np.stack([near, far]), [camera],
                                           np.random.default_rng(0))
    assert (keypoints.confidence[:, 0].max(axis=-1) > 0).sum(axis=1).tolist() == [1] * 5
    alone = simulated_people_keypoints(far[None], [camera], np.random.default_rng(0))
    assert (alone.confidence > 0).sum(axis=-1).min() >= 13  # all but the BODY_25B pelvis/head


@pytest.mark.filterwarnings("ignore:.*decodes as 1080x1920:UserWarning")
def test_the_real_one_person_trial_is_one_person_despite_false_detections(shared_data, tmp_path):
    from eetrack.datasets.pose2sim import import_pose2sim
    from eetrack.io.sequence import SequenceFolder
    from eetrack.observation.keypoints.association import associate
    from tests.datasets.test_pose2sim import _project

    project = _project(shared_data / "pose2sim-balancing", tmp_path / "project")
    seq = import_pose2sim(project, tmp_path / "seq", link=True, image_scale=0.5)
    with SequenceFolder.open(seq) as sequence:
        keypoints = sequence.keypoints
        assert (keypoints.confidence > 0).any(axis=-1).sum(axis=-1).max() >= 2  # OpenPose's extras
        association = associate(keypoints, sequence.cameras)
    assert [(p.first_frame, p.last_frame) for p in association.people] == [(0, 99)]
