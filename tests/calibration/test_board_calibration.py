"""Board calibration end to end on rendered boards, and every bad input it must refuse."""

import cv2
import numpy as np
import pytest

from eetrack.calibration.board import calibrate_board
from eetrack.calibration.detect import CalibrationFailed, CameraDetections, detect_camera
from eetrack.calibration.extrinsics import chain_cameras, half_turn, world_from_board_axes
from eetrack.calibration.intrinsics import calibrate_intrinsics
from eetrack.cli import main
from eetrack.geometry.boards import BoardError, parse_board
from eetrack.geometry.cameras import Camera
from eetrack.io.calibration import read_calibration_toml
from eetrack.synthetic.board import board_scene, render_board, subpixel_rays

SPEC = "charuco:7x5:0.09:0.07:4X4_50"


def _floor_pose(offset) -> np.ndarray:
    """The board lying face up, level, its origin at ``offset`` (x, y, z)."""
    pose = np.eye(4)
    pose[:3, :3] = world_from_board_axes(floor=True)[:3, :3]
    pose[:3, 3] = offset
    return pose


def _floor_offset(cameras, board) -> np.ndarray:
    """Where the board lying level on a table (0.9 m) looks largest in the smaller of its
    images in the first two cameras, well inside both (on the floor it is too far here)."""
    best, size = None, 0.0
    for x in np.linspace(-1.5, 1.5, 31):
        for y in np.linspace(-1.5, 1.5, 31):
            pose = _floor_pose((x, y, 0.9))
            corners = board.corners @ pose[:3, :3].T + pose[:3, 3]
            pix = [c.project(corners) for c in cameras[:2]]
            if all(np.all(c.in_image(p, margin=40)) for c, p in zip(cameras, pix, strict=False)):
                smaller = min(cv2.contourArea(cv2.convexHull(p.astype(np.float32))) for p in pix)
                if smaller > size:
                    best, size = np.array([x, y, 0.9]), smaller
    assert best is not None, "no floor place seen by both cameras"
    return best


def _write(folder, scene, poses, rng):
    for cam in scene.cameras:
        (folder / cam.name).mkdir(parents=True)
        rays = subpixel_rays(cam)
        for k, pose in enumerate(poses):
            image = render_board(cam, scene.board, pose, rng, rays=rays)
            cv2.imwrite(str(folder / cam.name / f"{k:06d}.png"), image)
    return [folder / cam.name for cam in scene.cameras]


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """4 cameras at 640x480, 24 board poses; frame 0 the board on the floor seen by cam1, cam2."""
    board = parse_board(SPEC)
    rng = np.random.default_rng(11)
    scene = board_scene(board, rng, n_poses=28, size=(640, 480), radius_m=2.0)
    offset = _floor_offset(scene.cameras, board)
    poses = np.concatenate([[_floor_pose(offset)], scene.poses])
    folders = _write(tmp_path_factory.mktemp("board"), scene, poses, rng)
    return scene, folders, offset


def test_calibrate_board_command_recovers_the_rendered_cameras(rendered, tmp_path, capsys):
    scene, folders, offset = rendered
    out, report = tmp_path / "calibration.toml", tmp_path / "report.txt"
    code = main(["calibrate", "board", *map(str, folders), "--board", SPEC, "--out", str(out),
                 "--report", str(report), "--floor"])
    printed = capsys.readouterr().out
    assert code == 0
    for cam in scene.cameras:
        line = next(x for x in printed.splitlines() if x.startswith(f"{cam.name} RMS "))
        assert float(line.split()[2]) < 0.5
    assert "cam1-cam2 RMS" in printed
    cameras = read_calibration_toml(out)
    assert [c.name for c in cameras] == [c.name for c in scene.cameras]
    # --floor: frame 0's level board is the world (z = 0 its plane): no alignment needed
    for got, true in zip(cameras, scene.cameras, strict=True):
        assert abs(got.K[0, 0] / true.K[0, 0] - 1) < 0.015
        assert np.abs(got.K[:2, 2] - true.K[:2, 2]).max() < 6
        assert np.linalg.norm(got.centre - (true.centre - offset)) < 0.03
        angle = np.linalg.norm(cv2.Rodrigues(got.R @ true.R.T)[0])
        assert np.rad2deg(angle) < 1.0  # the world is one board pose: its error is in all
    text = report.read_text()
    assert "world frame: the board's pose in frame 0" in text and "z = 0" in text
    assert "metadata" in out.read_text() and "rms_camera_px" in out.read_text()


def test_pose2sim_output_and_refusal_to_overwrite(rendered, tmp_path, capsys):
    _, folders, _ = rendered
    out = tmp_path / "Calib_board.toml"
    assert main(["calibrate", "board", *map(str, folders[:2]), "--board", SPEC,
                 "--out", str(out)]) == 0
    text = out.read_text()
    assert "adjusted = false" in text and "distortions = [" in text
    cameras = read_calibration_toml(out)
    assert len(cameras) == 2 and np.all(cameras[0].dist[4] == 0)
    before = out.read_bytes()
    capsys.readouterr()
    assert main(["calibrate", "board", *map(str, folders[:2]), "--board", SPEC,
                 "--out", str(out)]) == 2
    assert "exists; pass --overwrite" in capsys.readouterr().err
    assert out.read_bytes() == before


def test_without_floor_the_world_is_the_upright_reference_board(rendered):
    scene, folders, offset = rendered
    board = scene.board
    dets = [detect_camera(f, board) for f in folders]
    cal = calibrate_board(dets, board)
    # the world is the reference board turned: X along its rows, Z = board -y, Y = board z
    world_from_true = world_from_board_axes(False) @ np.linalg.inv(_floor_pose(offset))
    for got, true in zip(cal.cameras, scene.cameras, strict=True):
        expected = world_from_true[:3, :3] @ true.centre + world_from_true[:3, 3]
        assert np.linalg.norm(got.centre - expected) < 0.03


def _detections_of(board, camera, poses, name=None, frames=None):
    """Exact corner pixels of ``poses`` (no rendering)."""
    det = CameraDetections(name or camera.name, camera.size)
    for k, pose in enumerate(poses):
        det.frames.append(k if frames is None else frames[k])
        det.ids.append(np.arange(len(board.corners)))
        det.pixels.append(camera.project(board.corners @ pose[:3, :3].T + pose[:3, 3]))
    det.n_frames = len(poses)
    return det


def _poses_in_front(camera, board, tilts_deg, rng):
    out = []
    for tilt in tilts_deg:
        R = cv2.Rodrigues(np.deg2rad(tilt) * np.array([np.cos(a := rng.uniform(0, 6.3)),
                                                        np.sin(a), 0.0]))[0]
        cam_from_board = np.eye(4)
        cam_from_board[:3, :3] = R
        cam_from_board[:3, 3] = R @ -np.array([*board.size_m, 0]) / 2 + [rng.normal(0, .05),
                                                                        rng.normal(0, .05), 1.2]
        out.append(np.linalg.inv(_matrix(camera)) @ cam_from_board)
    return out


def test_degenerate_and_too_few_views_name_the_camera():
    board = parse_board(SPEC)
    cam = Camera("left", (640, 480), [[600, 0, 320], [0, 600, 240], [0, 0, 1]],
                 [-0.2, 0.05, 0, 0, 0])
    rng = np.random.default_rng(0)
    flat = _detections_of(board, cam, _poses_in_front(cam, board, [0, 1, 2, 3, 2, 1, 3, 0], rng))
    with pytest.raises(CalibrationFailed, match="camera left: degenerate views"):
        calibrate_intrinsics(board, flat)
    few = _detections_of(board, cam, _poses_in_front(cam, board, [30, 40, 20], rng))
    with pytest.raises(CalibrationFailed, match="camera left: the board was found in 3 of 3"):
        calibrate_intrinsics(board, few)
    good = _detections_of(board, cam, _poses_in_front(cam, board, [20, 35, 45, 30, 25, 40], rng))
    got = calibrate_intrinsics(board, good).camera
    assert np.abs(got.K - cam.K).max() < 0.05 and np.abs(got.dist - cam.dist).max() < 1e-4


def test_a_camera_sharing_no_view_is_named():
    board = parse_board(SPEC)
    eye = np.eye(4)
    eye[2, 3] = 1.5
    frames = [[0, 1, 2], [1, 2, 5], [7, 8]]
    poses = [np.array([eye] * len(f)) for f in frames]
    with pytest.raises(CalibrationFailed, match=r"camera\(s\) c never see the board at the "
                                                r"same time as a, b \(c shares no view"):
        chain_cameras(board, ["a", "b", "c"], frames, poses)
    with pytest.raises(CalibrationFailed, match="1 camera given"):
        chain_cameras(board, ["a"], frames[:1], poses[:1])


def _matrix(cam: Camera) -> np.ndarray:
    return np.vstack([np.hstack([cam.R, cam.t[:, None]]), [0, 0, 0, 1]])


def test_checkerboard_half_turn_is_resolved():
    """A camera whose checkerboard corners come reversed in some frames is still chained."""
    board = parse_board("checkerboard:7x6:0.05")
    rng = np.random.default_rng(3)
    cams = [Camera.look_at(n, (640, 480), 600, eye, [0, 0, 1]) for n, eye in
            (("a", [2, 0, 1.5]), ("b", [0, 2, 1.5]))]
    poses = []
    for _ in range(4):
        pose = np.eye(4)
        pose[:3, :3] = cv2.Rodrigues(rng.normal(0, 0.5, 3))[0]
        pose[:3, 3] = rng.normal(0, 0.2, 3) + np.array([0, 0, 1])
        poses.append(pose)
    flipped = [False, True, False, True]
    views = [np.array([_matrix(cams[0]) @ p for p in poses]),
             np.array([_matrix(cams[1]) @ p @ (half_turn(board) if f else np.eye(4))
                       for p, f in zip(poses, flipped, strict=True)])]
    chain = chain_cameras(board, ["a", "b"], [[0, 1, 2, 3]] * 2, views)
    assert list(chain.reversed[1]) == flipped
    a_from_b = np.linalg.inv(chain.world_from_camera[0]) @ chain.world_from_camera[1]
    np.testing.assert_allclose(a_from_b, _matrix(cams[0]) @ np.linalg.inv(_matrix(cams[1])),
                               atol=1e-9)
    # the corner order reversed is the board turned by half a turn: corner i -> N - 1 - i
    turned = board.corners @ half_turn(board)[:3, :3].T + half_turn(board)[:3, 3]
    np.testing.assert_allclose(turned, board.corners[::-1], atol=1e-12)


@pytest.mark.parametrize("spec, message", [
    ("charuco:7x5:0.04:0.05:4X4_50", "markers .0.05 m. must be smaller"),
    ("charuco:7x5:0.04:0.03:4X4_3", "unknown ArUco dictionary"),
    ("charuco:20x20:0.04:0.03:4X4_50", "has 200 markers but DICT_4X4_50 only 50"),
    ("checkerboard:7:0.04", "COLSxROWS must look like 7x5"),
    ("charuco:7x5:0.04", "expected charuco:COLSxROWS"),
    ("checkerboard:7x5:-1", "SQUARE_M must be positive"),
    ("checkerboard:6x6:0.05", "square checkerboard looks the same turned by a quarter"),
])
def test_bad_board_specs(spec, message):
    with pytest.raises(BoardError, match=message):
        parse_board(spec)


def test_bad_inputs_are_one_line_and_write_nothing(rendered, tmp_path, capsys):
    _, folders, _ = rendered
    out = tmp_path / "calibration.toml"

    def fails(*inputs, board=SPEC):
        code = main(["calibrate", "board", *map(str, inputs), "--board", board,
                     "--out", str(out)])
        err = capsys.readouterr().err.strip()
        assert code == 2 and len(err.splitlines()) == 1 and not out.exists()
        return err

    assert "1 camera given" in fails(folders[0])
    video = tmp_path / "cam9.mp4"
    video.write_bytes(b"not a video" * 100)
    assert f"{video}: unreadable video" in fails(folders[0], video)
    blank = tmp_path / "blank"
    blank.mkdir()
    for k in range(3):
        cv2.imwrite(str(blank / f"{k:06d}.png"), np.full((480, 640, 3), 128, np.uint8))
    assert "camera blank: no board found in 3 frames" in fails(folders[0], blank)
    # the printed board has 17 markers (7x5); a 3x3 board's spec knows only ids 0..3
    err = fails(*folders[:2], board="charuco:3x3:0.09:0.07:4X4_50")
    assert "camera cam1" in err and "--board" in err
    assert "no board found" in fails(*folders[:2], board="charuco:7x5:0.09:0.07:5X5_50")
    # a larger board's spec: the printed markers are its first ids, the corners never fit
    assert "though its markers were seen" in fails(*folders[:2],
                                                   board="charuco:9x7:0.09:0.07:4X4_50")


def test_frame_step_on_a_video(rendered, tmp_path):
    scene, folders, _ = rendered
    video = tmp_path / "cam1.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (640, 480))
    files = sorted(folders[0].iterdir())[:8]
    for f in files:
        writer.write(cv2.imread(str(f)))
    writer.release()
    every = detect_camera(folders[0], scene.board)
    stepped = detect_camera(video, scene.board, step=3)
    assert stepped.name == "cam1" and stepped.n_frames == 3
    assert stepped.frames == [f for f in every.frames if f < 8 and f % 3 == 0]


def test_checkerboard_calibration_of_two_rendered_cameras(tmp_path):
    """findChessboardCornersSB's corner order may turn by half between cameras: still calibrated."""
    board = parse_board("checkerboard:8x6:0.09")
    rng = np.random.default_rng(7)
    scene = board_scene(board, rng, n_poses=32, size=(640, 480), radius_m=2.0)
    keep = [k for k, wanted in enumerate(scene.intended) if set(wanted) <= {0, 1}]
    two = type(scene)(scene.cameras[:2], board, scene.poses[keep], [scene.intended[k]
                                                                    for k in keep])
    folders = _write(tmp_path, two, two.poses, rng)
    cal = calibrate_board([detect_camera(f, board) for f in folders], board)
    assert cal.shared[("cam1", "cam2")] >= 2
    assert max(cal.bundle.rms_camera.values()) < 0.3
    true_a_from_b = _matrix(scene.cameras[0]) @ np.linalg.inv(_matrix(scene.cameras[1]))
    got_a_from_b = _matrix(cal.cameras[0]) @ np.linalg.inv(_matrix(cal.cameras[1]))
    assert np.linalg.norm(got_a_from_b[:3, 3] - true_a_from_b[:3, 3]) < 0.02
    for got, true in zip(cal.cameras, two.cameras, strict=True):
        assert abs(got.K[0, 0] / true.K[0, 0] - 1) < 0.01
