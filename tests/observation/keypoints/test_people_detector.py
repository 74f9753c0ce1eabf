"""The region detector of several people: what the landmark model sees of a person's region, and
which of its keypoints are kept (a fake detector stands in for BlazePose)."""

import numpy as np
import pytest

from eetrack.geometry.body import J
from eetrack.geometry.body_mask import body_mask
from eetrack.io.keypoint_layouts import joint_sources
from eetrack.io.keypoints import to_joints15
from eetrack.io.sequence import SequenceFolder
from eetrack.observation.keypoints import people_detector as pd
from eetrack.observation.keypoints.association import associate
from eetrack.synthetic.crowd import crossing_walks, synthesize_people
from eetrack.synthetic.sequences import default_cameras
from tests.poses import random_walks


def _two_people(frames=21, seed=3):
    return crossing_walks(random_walks(2, frames, seed), frames)


def _overlapping_view(people, cameras, sign=1.0):
    """(t, c): the frame and camera where the two people's projected pelvises are nearest
    (``sign`` -1: farthest apart)."""
    best = None
    for t in range(people.shape[1]):
        for c, cam in enumerate(cameras):
            d = sign * np.linalg.norm(cam.project(people[0, t, J["pelvis"]])
                                      - cam.project(people[1, t, J["pelvis"]]))
            if best is None or d < best[0]:
                best = (d, t, c)
    return best[1], best[2]


def test_a_missing_head_is_put_above_the_thorax_and_a_known_one_kept():
    people = _two_people()
    joints = people[0, 10].copy()
    np.testing.assert_array_equal(pd._with_head(joints), joints)
    joints[J["head"]] = np.nan
    head = pd._with_head(joints)[J["head"]]
    trunk = joints[J["thorax"]] - joints[J["pelvis"]]
    np.testing.assert_allclose(head - joints[J["thorax"]], pd.HEAD_ABOVE * trunk)
    assert head[2] > joints[J["thorax"], 2] + 0.2  # above the shoulders, where the face is
    assert np.linalg.norm(head - people[0, 10, J["head"]]) < 0.15


def test_the_other_person_is_painted_over_except_where_the_person_hides_it():
    people = _two_people()
    cameras = default_cameras(4)
    t, c = _overlapping_view(people, cameras)
    camera = cameras[c]
    image = np.random.default_rng(0).integers(0, 100, (camera.height, camera.width, 3),
                                              dtype=np.uint8)
    bodies = [body_mask(people[p, t], camera, pd.OTHERS_WIDTH_M) for p in range(2)]
    near, far = np.argsort([bodies[0][1], bodies[1][1]])
    box = (0, 0, camera.width, camera.height)
    for k, other in ((near, far), (far, near)):
        shown, painted = pd._others_painted(image, box, bodies, k)
        own, theirs = bodies[k][0], bodies[other][0]
        assert (shown[painted] == 127).all() and (shown[~painted] == image[~painted]).all()
        if k == near:  # the farther one is painted only where the nearer one does not hide it
            np.testing.assert_array_equal(painted, theirs & ~own)
        else:  # the nearer one is painted all over, the person's own hidden pixels with it
            np.testing.assert_array_equal(painted, theirs)
        assert (own & theirs).any()  # the view is one where they overlap
    shown, painted = pd._others_painted(image, (10, 20, 110, 220), [bodies[0]], 0)
    inside = np.zeros_like(painted)
    inside[20:220, 10:110] = True
    np.testing.assert_array_equal(painted, ~inside)  # alone: everything outside the box
    assert (shown[inside] == image[inside]).all()


def test_keypoints_on_another_person_or_far_from_the_own_body_are_not_trusted():
    own = np.zeros((100, 80), dtype=bool)
    own[20:80, 30:40] = True
    painted = np.zeros_like(own)
    painted[50:60, 40:70] = True
    xy = np.array([[35.0, 30.0],   # on the own body
                   [45.0, 40.0],   # 5 px off it: kept
                   [60.0, 55.0],   # on the painted other person
                   [75.0, 25.0],   # 35 px off the own body
                   [-3.0, 10.0],   # outside the region
                   [np.nan, np.nan]])
    confidence = np.full(len(xy), 0.9)
    kept = pd._trusted(xy, confidence, painted, own, far_px=10.0)
    np.testing.assert_array_equal(kept, [0.9, 0.9, 0.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(confidence, 0.9)  # the input is left alone


class _Recorder:
    """A stand-in for BlazePose that finds nobody and keeps the images it was given."""

    def __init__(self):
        self.images = []

    def detect(self, image):
        self.images.append(image.copy())
        return np.full((33, 2), np.nan), np.zeros(33)


def test_a_person_mostly_hidden_by_a_nearer_one_is_not_looked_for_and_said_lost():
    people = _two_people()
    cameras = default_cameras(4)
    t, c = _overlapping_view(people, cameras)
    camera = cameras[c]
    image = np.zeros((camera.height, camera.width, 3), np.uint8)
    bodies = [body_mask(pd._with_head(people[p, t]), camera, pd.OTHERS_WIDTH_M)
              for p in range(2)]
    near, far = np.argsort([bodies[0][1], bodies[1][1]])
    assert pd._hidden_share(bodies, near) == 0.0
    own = bodies[far][0]
    hidden = pd._hidden_share(bodies, far)
    assert hidden == (own & bodies[near][0]).sum() / own.sum() > pd.HIDDEN_SHARE
    regions, lost = [_Recorder(), _Recorder()], []
    found = pd._detect_view(_Recorder(), image, camera, list(people[:, t]), 1, regions, lost)
    assert found == ([], []) and len(regions[far].images) == 0 and len(regions[near].images) == 1
    assert sorted(lost) == [0, 1]  # the hidden one, and the one where nobody was found


def test_apart_each_region_shows_its_person_and_the_search_sees_both_painted():
    people = _two_people()
    cameras = default_cameras(4)
    t, c = _overlapping_view(people, cameras, sign=-1.0)
    camera = cameras[c]
    image = np.zeros((camera.height, camera.width, 3), np.uint8)
    bodies = [body_mask(pd._with_head(people[p, t]), camera, pd.OTHERS_WIDTH_M)
              for p in range(2)]
    search, regions = _Recorder(), [_Recorder(), _Recorder()]
    found = pd._detect_view(search, image, camera, list(people[:, t]), 2, regions)
    assert found == ([], [])
    assert len(search.images) == 1  # one search, which found nobody
    for p, region in enumerate(regions):  # its own person shown, the other painted
        (shown,) = region.images
        u0, v0, u1, v1 = pd._box(camera.project(people[p, t]), camera.size, pd.REGION_MARGIN)
        inside = np.zeros(shown.shape[:2], dtype=bool)
        inside[v0:v1, u0:u1] = True
        own, other = bodies[p][0], bodies[1 - p][0]
        assert (shown[inside & ~other] == 0).all() and (shown[~inside | other] == 127).all()
        assert (own & inside).sum() > 0.9 * own.sum()
    np.testing.assert_array_equal(search.images[0][..., 0] == 127, bodies[0][0] | bodies[1][0])


def _blazepose(joints_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """BlazePose's 33 keypoints at joints' pixels (15, 2): each limb keypoint on its joint."""
    xy, confidence = np.full((33, 2), np.nan), np.zeros(33)
    for j, sources in enumerate(joint_sources("blazepose_33")):
        if len(sources) == 1:
            xy[sources[0]], confidence[sources[0]] = joints_px[j], 0.9
    return xy, confidence


def test_a_detection_is_the_persons_only_where_the_person_is_expected():
    people = _two_people()
    camera = default_cameras(4)[0]
    joints = people[0, 10]
    pixels = camera.project(joints)
    size = np.ptp(pixels, axis=0).max()
    xy, confidence = _blazepose(pixels)
    assert pd._agrees(xy, confidence, camera, joints)
    near, _ = _blazepose(pixels + np.array([0.8 * pd.AGREE * size, 0.0]))
    far, _ = _blazepose(pixels + np.array([1.2 * pd.AGREE * size, 0.0]))
    assert pd._agrees(near, confidence, camera, joints)
    assert not pd._agrees(far, confidence, camera, joints)
    other, _ = _blazepose(camera.project(people[1, 10]))
    assert pd._agrees(other, confidence, camera, people[1, 10])
    assert not pd._agrees(other, confidence, camera, joints)


def test_two_rendered_people_are_detected_each_in_its_own_place(tmp_path):
    """BlazePose itself on a render of two people: every detection the association gives a
    person lies on that person (not the other) in every view it is taken in."""
    pytest.importorskip("mediapipe")
    people = crossing_walks(random_walks(2, 40, 7), 40)[:, :10]
    cameras = default_cameras(4)
    path = synthesize_people(tmp_path / "scene", people, 60.0, cameras, seed=7)
    with SequenceFolder.open(path) as sequence:
        keypoints = pd.detect_people(sequence)
    association = associate(keypoints, cameras)
    assert len(association.people) == 2
    xy, _ = to_joints15(keypoints)
    limbs = [J[n] for n in ("l_shoulder", "r_shoulder", "l_hip", "r_hip", "l_knee", "r_knee")]
    own, taken = {0: [], 1: []}, 0
    for person in association.people:
        for t, views in person.detections.items():
            for c in np.flatnonzero(views >= 0):
                found = xy[t, c, views[c], limbs]
                known = np.isfinite(found).all(axis=1)
                if known.sum() < 2:
                    continue
                d = [np.median(np.linalg.norm(found[known] - cameras[c].project(
                    people[q, t])[limbs][known], axis=-1)) for q in range(2)]
                own[person.id - 1].append(d)
                taken += 1
    assert taken >= 2 * 10 * 3  # most views of most frames
    for p in (0, 1):
        d = np.array(own[p])
        q = int(np.argmin(np.median(d, axis=0)))  # the true person this one is
        assert (d[:, q] < d[:, 1 - q]).all()  # never the other's detection
        assert np.median(d[:, q]) < 15.0
