"""Unsynchronised cameras read in the first camera's time: frames, keypoints and masks shifted.

Camera c's frame k is the same instant as the reference's frame k + o_c, so its image for frame t
is its own frame t - o_c (a linear blend of neighbours for a fraction): checked on images whose
grey level is the frame number, keypoints that move linearly and masks numbered by frame.
"""

import numpy as np
import pytest

from eetrack.geometry.cameras import Camera
from eetrack.io.frame_sources import common_frames, own_frames
from eetrack.io.keypoint_layouts import LAYOUTS
from eetrack.io.keypoints import KEYPOINTS_FILE, Keypoints2D, save_keypoints
from eetrack.io.person_masks import MASKS_FILE, PersonMasks, save_masks
from eetrack.io.sequence import SequenceError, SequenceFolder, write_sequence

W, H, T = 32, 24, 8
NAMES = ("c0", "c1")


def grey(k: float) -> float:
    """The grey level of own frame k (also between frames: the images blend linearly)."""
    return 10.0 * k + 20.0


@pytest.fixture
def numbered(tmp_path):
    """Two cameras, 8 frames whose grey level is 10 k + 20, keypoints at x = k + 100, masks."""
    cameras = [Camera.look_at(n, (W, H), 30.0, [3 * np.cos(a), 3 * np.sin(a), 1.5], [0, 0, 1])
               for n, a in zip(NAMES, (0.0, 1.6), strict=True)]
    frames = [[np.full((H, W, 3), grey(k), np.uint8) for _ in cameras] for k in range(T)]
    path = write_sequence(tmp_path / "seq", cameras, iter(frames), fps=50.0)
    names = LAYOUTS["body_25b"]
    xy = np.full((T, 2, 1, len(names), 2), np.nan)
    conf = np.zeros((T, 2, 1, len(names)))
    xy[:, :, 0, 0, 0] = np.arange(T)[:, None] + 100.0
    xy[:, :, 0, 0, 1] = 5.0
    conf[:, :, 0, 0] = 0.8
    xy[4, 1, 0, 0], conf[4, 1, 0, 0] = np.nan, 0.0  # camera c1 misses the keypoint at frame 4
    save_keypoints(path / KEYPOINTS_FILE,
                   Keypoints2D(xy, conf, "body_25b", names, NAMES, "test"))
    masks = np.zeros((T, 2, 4, 4), bool)
    for k in range(T):
        masks[k, :, k % 4, 0] = True  # frame k marks row k mod 4
    save_masks(path / MASKS_FILE, PersonMasks.from_masks(masks, np.ones((T, 2), bool),
                                                         [(W, H)] * 2, NAMES))
    return path


def test_own_frames_interpolates_and_flags_outside():
    lo, hi, w, inside = own_frames([0, 3, 5, 9], 1.25, 8)
    assert lo.tolist() == [0, 1, 3, 7] and hi.tolist() == [0, 2, 4, 7]
    np.testing.assert_allclose(w, [0.0, 0.75, 0.75, 0.0])
    assert inside.tolist() == [False, True, True, False]
    lo, hi, w, inside = own_frames([2, 7], -1.0, 8)  # whole offsets: no blend
    assert lo.tolist() == [3, 7] and w.tolist() == [0.0, 0.0] and inside.tolist() == [True, False]


def test_common_frames():
    assert common_frames([], 8) == range(8)
    assert common_frames([0.0, 1.5], 8) == range(2, 8)
    assert common_frames([0.0, -2.0, 0.5], 8) == range(1, 6)
    assert common_frames([0.0, 9.0], 8) == range(0)


@pytest.mark.parametrize("offset", [2.0, 1.5, -1.25])
def test_frames_are_the_cameras_own_at_t_minus_offset(numbered, offset):
    with SequenceFolder.open(numbered, {"c0": 0.0, "c1": offset}) as seq:
        covered = seq.covered_frames
        assert covered == common_frames([0.0, offset], T)
        for t in covered:
            assert seq.image(t, "c0")[0, 0, 0] == grey(t)
            assert abs(float(seq.image(t, "c1")[0, 0, 0]) - grey(t - offset)) <= 0.5
        sampled = seq.sample(list(covered), "c1")
        streamed = [views[1] for _, views in seq.frames(covered.start, covered.stop)]
        for t, a, b in zip(covered, sampled, streamed, strict=True):
            np.testing.assert_array_equal(a, seq.image(t, "c1"))
            np.testing.assert_array_equal(b, a)


def test_keypoints_and_masks_follow_the_frames(numbered):
    with SequenceFolder.open(numbered) as own:
        assert own.keypoints.xy[3, 1, 0, 0, 0] == 103.0 and own.time_offsets is None
    with SequenceFolder.open(numbered, {"c0": 0.0, "c1": 1.5}) as seq:
        xy, conf = seq.keypoints.xy[:, 1, 0, 0, 0], seq.keypoints.confidence[:, 1, 0, 0]
        # own time t - 1.5; frame 0 and 1 are before c1's first frame; t = 5, 6 touch frame 4
        assert np.isnan(xy[[0, 1, 5, 6]]).all() and (conf[[0, 1, 5, 6]] == 0).all()
        np.testing.assert_allclose(xy[[2, 3, 4, 7]], np.array([2, 3, 4, 7]) - 1.5 + 100.0)
        np.testing.assert_allclose(conf[[2, 3, 4, 7]], 0.8)
        np.testing.assert_array_equal(seq.keypoints.xy[:, 0], own.keypoints.xy[:, 0])
        masks = seq.person_masks
        for t in range(2, T):  # the nearest own frame, rounding halves down
            assert masks.stored(t, 1)[(t - 2) % 4, 0] and masks.present[t, 1]
        assert not masks.present[:2, 1].any() and masks.present[:, 0].all()


@pytest.mark.parametrize(("offsets", "message"), [
    ({"c0": 0.0}, r"missing \['c1'\]"),
    ({"c0": 0.0, "c1": 1.0, "c9": 2.0}, r"not cameras: \['c9'\]"),
    ({"c0": 0.0, "c1": "2"}, "camera 'c1'.s time offset must be a number"),
    ({"c0": 0.0, "c1": float("nan")}, "must be a number"),
])
def test_bad_offsets_are_refused(numbered, offsets, message):
    with pytest.raises(SequenceError, match=message):
        SequenceFolder.open(numbered, offsets)
