"""The board renderer against its geometry: corners are detected where the camera projects them."""

import cv2
import numpy as np

from eetrack.geometry.boards import parse_board
from eetrack.geometry.cameras import Camera
from eetrack.synthetic.board import board_scene, render_board


def test_rendered_corners_are_detected_at_their_projections():
    board = parse_board("charuco:7x5:0.06:0.045:4X4_50")
    cam = Camera.look_at("c", (480, 360), 420.0, [0.0, -1.1, 1.2], [0.05, -0.2, 1.28],
                         dist=[-0.25, 0.06, 0.001, -0.001, 0.0])
    detector = cv2.aruco.CharucoDetector(board.charuco_board())
    rng = np.random.default_rng(0)
    errors = []
    for tilt in (0.0, 0.4, -0.5):
        pose = np.eye(4)
        R = cv2.Rodrigues(np.array([tilt, 0.3 * tilt, 0.1]))[0]
        pose[:3, :3] = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]) @ R  # face -y, rows level
        pose[:3, 3] = [0.0, -0.2, 1.3] - pose[:3, :3] @ [*np.array(board.size_m) / 2, 0]
        image = render_board(cam, board, pose, rng)
        assert image.shape == (360, 480, 3) and image.dtype == np.uint8
        corners, ids, _, _ = detector.detectBoard(image)
        assert ids is not None and len(ids) >= 18  # of 24: a few lost at the steepest tilt
        truth = cam.project(board.corners[ids.ravel()] @ pose[:3, :3].T + pose[:3, 3])
        errors.append(corners.reshape(-1, 2) - truth)
    errors = np.concatenate(errors)
    assert np.abs(errors.mean(axis=0)).max() < 0.05  # no bias (half-pixel conventions)
    assert np.sqrt(np.mean(np.sum(errors ** 2, axis=1))) < 0.3


def test_the_back_of_the_board_is_grey():
    board = parse_board("checkerboard:5x4:0.06")
    cam = Camera.look_at("c", (320, 240), 300.0, [0.0, -1.0, 1.0], [0.0, 0.0, 1.0])
    pose = np.eye(4)
    pose[:3, :3] = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # its face looks along +y
    pose[:3, 3] = [-0.15, 0.0, 1.12]
    image = render_board(cam, board, pose, np.random.default_rng(1), noise=0.0)
    assert np.abs(image.astype(int) - 128).max() <= 1


def test_scene_places_poses_for_one_camera_or_a_pair_never_all():
    board = parse_board("charuco:8x6:0.08:0.06:5X5_100")
    scene = board_scene(board, np.random.default_rng(2), n_poses=40)
    sizes = [len(w) for w in scene.intended]
    assert sizes.count(2) == 10 and sizes.count(1) == 30
    assert all(b == (a + 1) % 4 for a, b in (w for w in scene.intended if len(w) == 2))
    assert len(scene.cameras) == 4 and scene.poses.shape == (40, 4, 4)
    assert len({round(c.K[0, 0], 3) for c in scene.cameras}) == 4  # each its own lens
