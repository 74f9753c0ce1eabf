"""Overlays of several people: each person's skeleton in the colour of its identity."""

import cv2
import numpy as np
import pytest

from eetrack.geometry.body import JOINT_NAMES, BodyShape, forward_kinematics
from eetrack.geometry.cameras import Camera
from eetrack.io.sequence import SequenceFolder, write_sequence
from eetrack.reporting.people_overlays import PERSON_COLORS, person_color, save_people_overlays

SIZE = (320, 240)


def _standing(x: float, y: float) -> np.ndarray:
    pose = np.zeros(36)
    pose[:3] = (x, y, 0.95)
    return forward_kinematics(pose, BodyShape())


@pytest.fixture
def sequence(tmp_path):
    cameras = [Camera.look_at("C1", SIZE, 300, eye=(5, 0, 1.5), target=(0, 0, 0.9))]
    frames = [[np.full((SIZE[1], SIZE[0], 3), 30, np.uint8)] for _ in range(5)]
    with SequenceFolder.open(write_sequence(tmp_path / "seq", cameras, frames, fps=25)) as seq:
        yield seq


def _colour_pixels(image: np.ndarray, colour) -> np.ndarray:
    """(N, 2) (u, v) of the pixels within 40 of ``colour`` in every channel."""
    v, u = np.nonzero(np.abs(image.astype(int) - colour).max(axis=2) < 40)
    return np.column_stack([u, v])


def test_each_person_is_drawn_in_the_colour_of_its_id_where_it_stands(sequence, tmp_path):
    people = np.stack([np.repeat(_standing(0, -0.8)[None], 5, 0),
                       np.repeat(_standing(0, 0.8)[None], 5, 0)])
    people[1, :2] = np.nan  # the second person enters at frame 2
    ids = np.array([3, 1])
    paths = save_people_overlays(sequence, people, np.arange(5), ids, tmp_path / "out",
                                 max_frames=2)
    assert [p.name for p in paths] == ["overlay_000000.png", "overlay_000004.png"]
    camera = sequence.cameras[0]
    first, last = (cv2.imread(str(p))[:SIZE[1] - 30] for p in paths)  # above the label
    for image, present in ((first, [0]), (last, [0, 1])):
        for p in (0, 1):
            drawn = _colour_pixels(image, person_color(ids[p]))
            if p not in present:
                assert len(drawn) == 0
                continue
            u = camera.project(people[p, 4])[:, 0]
            assert len(drawn) > 30
            assert (drawn[:, 0] > u.min() - 8).all() and (drawn[:, 0] < u.max() + 8).all()
    assert person_color(1) != person_color(3)
    assert person_color(1 + len(PERSON_COLORS)) == person_color(1)


def test_people_overlays_refuse_joints_of_the_wrong_shape(sequence, tmp_path):
    with pytest.raises(ValueError, match="joints"):
        save_people_overlays(sequence, np.zeros((2, 4, len(JOINT_NAMES), 3)), np.arange(5),
                             np.array([1, 2]), tmp_path / "out")
