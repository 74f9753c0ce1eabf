"""The sequence folder: write_sequence, SequenceFolder.open and its validation, GroundTruth."""

import dataclasses
import os
import warnings

import cv2
import numpy as np
import pytest

from eetrack.geometry.body import JOINT_NAMES, BodyShape, forward_kinematics
from eetrack.geometry.cameras import Camera
from eetrack.io.calibration import read_calibration_toml, write_calibration_toml
from eetrack.io.sequence import GroundTruth, SequenceError, SequenceFolder, write_sequence
from tests.poses import make_pose

W, H = 32, 24


def standing(rng, n_frames: int) -> np.ndarray:
    """A standing subject's joints (Z up, metres) with a little noise, (n_frames, 15, 3)."""
    joints = forward_kinematics(make_pose(), BodyShape())
    return joints + rng.normal(scale=0.01, size=(n_frames, 15, 3))


def make_cameras():
    return [Camera.look_at(f"c{i}", (W, H), 30.0, [3 * np.cos(a), 3 * np.sin(a), 1.5], [0, 0, 1],
                           dist=[0.01 * i, 0, 0, 0, 0])
            for i, a in enumerate([0.0, 1.6])]


@pytest.fixture
def tiny(tmp_path):
    """A 2-camera, 3-frame sequence on disk and what was written."""
    rng = np.random.default_rng(0)
    cameras = make_cameras()
    frames = [[rng.integers(0, 256, (H, W, 3), dtype=np.uint8) for _ in cameras]
              for _ in range(3)]
    joints = standing(rng, 3)
    joints[1, 4] = np.nan  # frame 1 becomes invalid
    truth = GroundTruth(joints, valid=np.array([True, True, False]))
    path = write_sequence(tmp_path / "seq", cameras, iter(frames), truth, fps=50.0,
                          body={"stature_m": 1.72})
    return path, cameras, frames, truth


def test_write_then_open_round_trip(tiny):
    path, cameras, frames, truth = tiny
    with SequenceFolder.open(path) as seq:
        assert seq.path == path and seq.camera_names == ["c0", "c1"]
        assert seq.n_frames == 3 and seq.fps == 50.0 and seq.image_size == (W, H)
        assert seq.body == {"stature_m": 1.72}
        for a, b in zip(seq.cameras, cameras, strict=True):
            for attr in ("K", "dist", "R", "t"):
                # calibration.toml keeps 12 significant digits
                np.testing.assert_allclose(getattr(a, attr), getattr(b, attr), rtol=1e-11,
                                           atol=1e-11)
        for t in range(3):
            for c in range(2):
                np.testing.assert_array_equal(seq.image(t, c), frames[t][c])
        np.testing.assert_array_equal(seq.image(2, "c1"), frames[2][1])
        ts, views = zip(*seq.frames(1, 3), strict=True)
        assert ts == (1, 2)
        np.testing.assert_array_equal(views[1][0], frames[2][0])
        # write_sequence keeps the ground truth to the nanometre
        np.testing.assert_allclose(seq.groundtruth.joints, truth.joints, rtol=0, atol=5e-10)
        np.testing.assert_array_equal(seq.groundtruth.valid, [True, False, False])
        np.testing.assert_array_equal(seq.world_from_file, np.eye(4))
        with pytest.raises(IndexError, match="frame 3 out of range"):
            seq.image(3, 0)
        with pytest.raises(KeyError, match="no camera 'c7'"):
            seq.image(0, "c7")


def test_write_sequence_streams(tmp_path):
    cameras = make_cameras()
    out = tmp_path / "s"

    def frames():
        for t in range(3):
            if t:  # the previous frame is on disk (in the folder being written) before the next
                partial, = tmp_path.glob(".s.partial-*")
                assert (partial / "images" / "c1" / f"{t - 1:06d}.png").is_file()
            yield [np.full((H, W, 3), t, np.uint8)] * 2

    write_sequence(out, cameras, frames())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s"]  # moved into place, whole
    seq = SequenceFolder.open(out)
    assert seq.n_frames == 3 and seq.fps == 60.0 and seq.body == {} and seq.groundtruth is None


def test_write_sequence_errors(tmp_path, tiny):
    cameras = make_cameras()
    good = [np.zeros((H, W, 3), np.uint8)] * 2
    with pytest.raises(ValueError, match="exists and is not an empty folder"):
        write_sequence(tiny[0], cameras, [good])
    with pytest.raises(ValueError, match=r"frame 1, camera 'c1': expected a uint8 image"):
        write_sequence(tmp_path / "a", cameras, [good, [good[0], good[0][:, :-1]]])
    with pytest.raises(ValueError, match="frame 0 has 1 images for 2 cameras"):
        write_sequence(tmp_path / "b", cameras, [good[:1]])
    with pytest.raises(ValueError, match="ground truth has 3 frames, images 1"):
        write_sequence(tmp_path / "c", cameras, [good], GroundTruth(np.zeros((3, 15, 3))))


def test_groundtruth_reorders_and_validates():
    rng = np.random.default_rng(1)
    joints = rng.normal(size=(2, 15, 3))
    order = np.random.default_rng(2).permutation(15)
    truth = GroundTruth(joints[:, order], joint_names=tuple(np.array(JOINT_NAMES)[order]))
    np.testing.assert_array_equal(truth.joints, joints)
    assert truth.joint_names == JOINT_NAMES and truth.valid.all()
    with pytest.raises(ValueError, match=r"unknown \['nose'\]"):
        GroundTruth(joints, joint_names=("nose", *JOINT_NAMES[1:]))
    with pytest.raises(ValueError, match=r"shape \(T, 15, 3\), got \(2, 14, 3\)"):
        GroundTruth(joints[:, :14])
    with pytest.raises(ValueError, match=r"valid must have shape \(2,\)"):
        GroundTruth(joints, valid=np.ones(3, bool))


# --------------------------------------------------------------------------- bad sequences
def open_error(path) -> str:
    with pytest.raises(SequenceError) as info:
        SequenceFolder.open(path)
    return str(info.value)


def test_missing_calibration(tiny):
    (tiny[0] / "calibration.toml").unlink()
    assert "missing calibration.toml" in open_error(tiny[0])


def test_no_frames_folder(tiny):
    (tiny[0] / "images").rename(tiny[0] / "frames")
    assert "no images/ or videos/ folder" in open_error(tiny[0])


def test_missing_camera_folder(tiny):
    (tiny[0] / "images" / "c1").rename(tiny[0] / "elsewhere")
    message = open_error(tiny[0])
    assert "images: no image folder for calibrated camera(s) ['c1']" in message


def test_extra_camera_folder(tiny):
    (tiny[0] / "images" / "c9").mkdir()
    assert "image folder(s) ['c9'] are not cameras of calibration.toml" in open_error(tiny[0])


def test_frame_counts_differ(tiny):
    (tiny[0] / "images" / "c1" / "000002.png").unlink()
    assert "frame counts differ between cameras: c0 3, c1 2" in open_error(tiny[0])


def test_unreadable_image(tiny):
    first = tiny[0] / "images" / "c1" / "000000.png"
    first.write_bytes(b"not a png")
    assert open_error(tiny[0]) == f"{first}: unreadable image"


def test_unreadable_later_image_is_named_when_read(tiny):
    last = tiny[0] / "images" / "c0" / "000002.png"
    last.write_bytes(b"not a png")
    seq = SequenceFolder.open(tiny[0])
    with pytest.raises(SequenceError, match=r"000002\.png: unreadable image"):
        list(seq.frames())


def test_image_size_differs_from_calibration(tiny):
    first = tiny[0] / "images" / "c0" / "000000.png"
    cv2.imwrite(str(first), np.zeros((H, W - 4, 3), np.uint8))
    message = open_error(tiny[0])
    assert message == f"{first}: image is {W - 4}x{H} but camera 'c0' is calibrated for {W}x{H}"


def test_bad_calibration(tiny):
    path = tiny[0] / "calibration.toml"
    path.write_text(path.read_text().replace("matrix = [[30.0", "matrix = [[nan", 1))
    message = open_error(tiny[0])
    assert str(path) in message and "[c0]" in message and "matrix contains non-finite" in message


def test_groundtruth_wrong_shape(tiny):
    path = tiny[0] / "groundtruth.npz"
    np.savez(path, joints=np.zeros((3, 14, 3)))
    assert open_error(tiny[0]) == (f"{path}: ground truth joints must have shape (T, 15, 3), "
                                   "got (3, 14, 3)")


def test_groundtruth_frame_count(tiny):
    path = tiny[0] / "groundtruth.npz"
    GroundTruth(np.zeros((2, 15, 3))).save(path)
    assert open_error(tiny[0]) == f"{path}: 2 frames of ground truth but 3 frames of images"


def test_groundtruth_unknown_names(tiny):
    path = tiny[0] / "groundtruth.npz"
    np.savez(path, joints=np.zeros((3, 15, 3)), joint_names=np.array(["neck", *JOINT_NAMES[1:]]))
    message = open_error(tiny[0])
    assert str(path) in message and "unknown ['neck']" in message


@pytest.mark.parametrize(("text", "message"), [
    ('up_axis = "x"', 'up_axis must be "z" or "y", got \'x\''),
    ('units = "inch"', "units must be one of ['m', 'cm', 'mm'], got 'inch'"),
    ("fps = -3", "fps must be a positive number, got -3"),
    ("fps = [", "not a valid TOML file"),
])
def test_bad_sequence_toml(tiny, text, message):
    path = tiny[0] / "sequence.toml"
    path.write_text(text)
    assert open_error(tiny[0]).startswith(f"{path}: {message}")


def test_unknown_sequence_keys_warn(tiny):
    path = tiny[0] / "sequence.toml"
    path.write_text('fps = 25\nframerate = 25\nsubject = "S1"\n')
    with pytest.warns(UserWarning, match=r"sequence.toml: unknown keys \['framerate', 'subject'\]"):
        seq = SequenceFolder.open(tiny[0])
    assert seq.fps == 25.0


def test_y_up_millimetre_sequence_converted_to_z_up_metres(tmp_path):
    """Cameras and joints in a Y-up millimetre world project identically after conversion."""
    rng = np.random.default_rng(4)
    file_cams = [Camera.look_at(f"c{i}", (W, H), 30.0, e, [0, 900, 0], up=[0, 1, 0])
                 for i, e in enumerate([[3000, 1500, 0], [0, 1500, 3000]])]
    file_joints = 1000 * standing(rng, 2)[..., [0, 2, 1]] * [1, 1, -1]  # Y up, millimetres
    frames = [[np.zeros((H, W, 3), np.uint8)] * 2] * 2
    path = write_sequence(tmp_path / "y", file_cams, frames, GroundTruth(file_joints))
    (path / "sequence.toml").write_text('up_axis = "y"\nunits = "mm"\n')
    seq = SequenceFolder.open(path)
    joints = seq.groundtruth.joints
    expected = 0.001 * np.stack([file_joints[..., 0], -file_joints[..., 2], file_joints[..., 1]],
                                axis=-1)
    np.testing.assert_allclose(joints, expected, atol=1e-12)
    for cam, file_cam in zip(seq.cameras, file_cams, strict=True):
        np.testing.assert_allclose(cam.project(joints), file_cam.project(file_joints), atol=1e-9)
        np.testing.assert_allclose(cam.centre, 0.001 * file_cam.centre[[0, 2, 1]] * [1, -1, 1],
                                   atol=1e-11)
    np.testing.assert_allclose(seq.file_from_world(joints), file_joints, atol=1e-9)
    np.testing.assert_allclose(seq.world_from_file[:3, :3] @ file_joints[0, 3], joints[0, 3])


# ---------------------------------------------------------------------------------- videos
def write_video(path, frames):
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (w, h))
    assert writer.isOpened()
    for frame in frames:
        writer.write(frame)
    writer.release()


@pytest.fixture
def video_sequence(tmp_path):
    cameras = make_cameras()
    path = tmp_path / "v"
    (path / "videos").mkdir(parents=True)
    write_calibration_toml(path / "calibration.toml", cameras)
    levels = [[40, 120, 200], [90, 160, 230]]
    for cam, level in zip(cameras, levels, strict=True):
        write_video(path / "videos" / f"{cam.name}.avi",
                    [np.full((H, W, 3), v, np.uint8) for v in level])
    return path, levels


def test_video_sequence(video_sequence):
    path, levels = video_sequence
    with SequenceFolder.open(path) as seq:
        assert seq.n_frames == 3
        means = [[view.mean() for view in views] for _, views in seq.frames()]
        np.testing.assert_allclose(means, np.transpose(levels), atol=3)  # MJPG is lossy
        assert seq.image(2, 1).shape == (H, W, 3)
        assert seq.image(2, 1).mean() == pytest.approx(230, abs=3)  # seek back
        assert seq.image(0, 1).mean() == pytest.approx(90, abs=3)


def test_narrower_video_is_padded_with_a_warning(video_sequence):
    path, _ = video_sequence
    video = path / "videos" / "c1.avi"
    write_video(video, [np.full((H, W - 4, 3), 100, np.uint8)] * 3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # opening (evaluate, export: no frame read) is silent
        seq = SequenceFolder.open(path)
    with pytest.warns(UserWarning, match=f"c1.avi: decodes as {W - 4}x{H}.*padding") as said:
        image = seq.image(1, "c1")
        seq.image(2, "c1")
    assert len([w for w in said if "padding" in str(w.message)]) == 1  # once, not every frame
    assert image.shape == (H, W, 3)
    assert (image[:, -4:] == image[:, -5:-4]).all()  # edge replicated, no false edge


def test_bad_videos(video_sequence):
    path, _ = video_sequence
    video = path / "videos" / "c1.avi"
    write_video(video, [np.zeros((H, 2 * W, 3), np.uint8)] * 3)
    assert open_error(path) == (f"{video}: image is {2 * W}x{H} but camera 'c1' is calibrated "
                                f"for {W}x{H}")
    video.write_bytes(b"garbage")
    assert str(video) in open_error(path)
    (path / "videos" / "c1.mp4").write_bytes(b"")
    assert "several videos for camera 'c1'" in open_error(path)


def test_real_pose2sim_videos(shared_data, tmp_path):
    data = shared_data / "pose2sim-balancing"
    cameras = read_calibration_toml(data / "calibration" / "Calib_scene_charuco_pose2sim.toml")
    # the charuco names are int_camXX_img, the videos camXX.mp4
    cameras = [dataclasses.replace(c, name=c.name.removeprefix("int_").removesuffix("_img"))
               for c in cameras]
    (tmp_path / "videos").mkdir()
    for cam in cameras:
        os.symlink(data / "videos" / f"{cam.name}.mp4", tmp_path / "videos" / f"{cam.name}.mp4")
    write_calibration_toml(tmp_path / "calibration.toml", cameras)
    seq = SequenceFolder.open(tmp_path)
    assert seq.n_frames == 100 and seq.camera_names == ["cam01", "cam02", "cam03", "cam04"]
    with pytest.warns(UserWarning, match="decodes as 1080x1920") as record:
        _, views = next(seq.frames(0, 1))
    assert len(record) == 2  # cam01 and cam02, when their frames are read
    assert [v.shape for v in views] == [(1920, 1088, 3)] * 4
    assert all(v.std() > 10 for v in views)  # real content, not blank frames


def test_a_truncated_video_is_one_line_of_eetrack_and_none_of_ffmpeg(video_sequence, tmp_path):
    """FFmpeg's own complaint is silenced (a fresh process: it reads the setting once)."""
    import subprocess
    import sys

    path, _ = video_sequence
    (path / "videos" / "c1.avi").unlink()
    mp4 = path / "videos" / "c1.mp4"
    writer = cv2.VideoWriter(str(mp4), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (W, H))
    for _ in range(3):
        writer.write(np.full((H, W, 3), 100, np.uint8))
    writer.release()
    data = mp4.read_bytes()
    env = {k: v for k, v in os.environ.items()
           if k not in ("OPENCV_FFMPEG_LOGLEVEL", "OPENCV_LOG_LEVEL")}
    # cut where FFmpeg says "moov atom not found", OpenCV "Could not find decoder", FFmpeg
    # "error reading header" (all three print their own line when not silenced)
    for n in (100, len(data) // 2, 800):
        mp4.write_bytes(data[:n])
        run = subprocess.run([sys.executable, "-c", "import sys; from eetrack.cli import main; "
                              "sys.exit(main(sys.argv[1:]))", "track", str(path), "--out",
                              str(tmp_path / "out")], capture_output=True, text=True, env=env)
        assert run.returncode == 2
        assert run.stderr.strip().splitlines() == [run.stderr.strip()], run.stderr  # one line
        assert "unreadable video" in run.stderr or "no frame could be decoded" in run.stderr
    assert not (tmp_path / "out").exists()


def test_keypoints_follow_a_calibration_that_lists_the_cameras_in_another_order(small_sequence,
                                                                                 tmp_path):
    """The same cameras reordered in calibration.toml: the keypoints are reordered with them."""
    import shutil

    from eetrack.io.keypoints import KEYPOINTS_FILE, save_keypoints
    from tests.simulated_keypoints import simulated_keypoints

    seq = shutil.copytree(small_sequence, tmp_path / "seq")
    with SequenceFolder.open(seq) as s:
        cameras, truth = s.cameras, s.groundtruth.joints
    detected = simulated_keypoints(cameras, truth, np.random.default_rng(0))
    save_keypoints(seq / KEYPOINTS_FILE, detected)
    write_calibration_toml(seq / "calibration.toml", cameras[::-1])
    with SequenceFolder.open(seq) as s:
        assert s.camera_names == [c.name for c in cameras[::-1]]
        found = s.keypoints
    assert list(found.camera_names) == s.camera_names
    assert np.array_equal(found.xy, detected.xy[:, ::-1], equal_nan=True)


def test_a_video_cut_part_way_is_named_with_the_frames_that_decode(video_sequence):
    """The header lists 40 frames and about half decode: the file is named as damaged before
    the frame counts of the cameras are compared."""
    path, _ = video_sequence
    video = path / "videos" / "c1.avi"
    rng = np.random.default_rng(0)
    write_video(video, [rng.integers(0, 255, (H, W, 3), dtype=np.uint8) for _ in range(40)])
    video.write_bytes(video.read_bytes()[: video.stat().st_size // 2])
    with pytest.warns(UserWarning, match=r"c1.avi: only \d+ of the 40 frames its header lists "
                                         r"decode \(a damaged or truncated video\)"), \
            pytest.raises(SequenceError, match="frame counts differ"):
        SequenceFolder.open(path)
