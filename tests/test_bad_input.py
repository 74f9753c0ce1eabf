"""Bad input, as a new user makes it: one line naming the file or option, exit status 2.

Every case starts from a copy of the small synthetic walk, breaks one thing and runs the command
line; none may leave an output folder that looks complete. Cameras of different image sizes, each
correctly calibrated, are not bad input: they track.
"""

import json
import shutil

import cv2
import numpy as np
import pytest

from eetrack.cli import main
from eetrack.io.calibration import read_calibration_toml, write_calibration_toml

QUICK = 'particles = 100\nlayers = 3\n[chamfer]\nedge_points = 40\n'
TRACK = ["track", "{seq}", "--out", "{out}", "--config", "{config}", "--frames", "2:5",
         "--no-figures"]


@pytest.fixture
def paths(small_sequence, tmp_path):
    """A private copy of the small sequence, a quick configuration and an unused --out."""
    seq = tmp_path / "seq"
    shutil.copytree(small_sequence, seq)
    config = tmp_path / "quick.toml"
    config.write_text(QUICK)
    return {"seq": seq, "out": tmp_path / "out", "config": config, "tmp": tmp_path}


def run(args, paths, capsys):
    """Run the command; its exit status and its error line (the last line of stderr)."""
    code = main([a.format(**paths) for a in args])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert "Traceback" not in err
    reports = [p for p in paths["tmp"].rglob("report.json")
               if json.loads(p.read_text()).get("status") == "complete"]
    assert reports == []
    return code, lines[-1] if lines else ""


# ----------------------------------------------------------------------------------- helpers
def replace_in(path, old, new):
    text = path.read_text()
    assert old in text, (old, path)
    path.write_text(text.replace(old, new))


def append(path, text):
    path.write_text(path.read_text() + text)


def change_groundtruth(seq, change):
    path = seq / "groundtruth.npz"
    with np.load(path) as data:
        arrays = dict(data)
    change(arrays)
    np.savez(path, **arrays)


def change_cameras(seq, change):
    path = seq / "calibration.toml"
    cameras = read_calibration_toml(path)
    write_calibration_toml(path, change(cameras))


def inverted(camera):
    """The camera with camera-to-world extrinsics written where world-to-camera belong."""
    from eetrack.geometry.cameras import Camera

    return Camera(camera.name, camera.size, camera.K, camera.dist, camera.R.T,
                  -camera.R.T @ camera.t)


def turned_away(camera):
    """The camera rotated by 180 degrees about its vertical axis, at the same place."""
    from eetrack.geometry.cameras import Camera

    flip = np.diag([-1.0, 1.0, -1.0])
    return Camera(camera.name, camera.size, camera.K, camera.dist, flip @ camera.R,
                  flip @ camera.t)


def off_image(camera):
    """The camera with its principal point far outside the image."""
    from eetrack.geometry.cameras import Camera

    K = camera.K.copy()
    K[0, 2] += 5000.0
    return Camera(camera.name, camera.size, K, camera.dist, camera.R, camera.t)


def in_millimetres(camera):
    """The camera with its translation in millimetres for a world in metres."""
    from eetrack.geometry.cameras import Camera

    return Camera(camera.name, camera.size, camera.K, camera.dist, camera.R, 1000.0 * camera.t)


def npz_of(path, **arrays):
    np.savez(path, **arrays)


def output_folder(paths, **arrays):
    """A fake output folder with a joints.npz of these arrays."""
    out = paths["tmp"] / "run"
    out.mkdir()
    np.savez(out / "joints.npz", **arrays)


def _joints(T=3):
    return np.zeros((T, 15, 3))


def _one(seq, camera):
    return seq / "images" / camera


EVALUATE = ["evaluate", "{tmp}/run", "{seq}"]
SEQ_TOML = "sequence.toml"

# (setup, arguments, fragments of the message); setup gets the paths and may break them
CASES = {
    # ------------------------------------------------------------------ the sequence folder
    "no_sequence_folder": (lambda p: shutil.rmtree(p["seq"]), TRACK, ["seq", "no such"]),
    "no_calibration": (lambda p: (p["seq"] / "calibration.toml").unlink(), TRACK,
                       ["missing calibration.toml"]),
    "calibration_not_toml": (lambda p: (p["seq"] / "calibration.toml").write_text("[C1\n"),
                             TRACK, ["calibration.toml"]),
    "calibration_nan": (lambda p: replace_in(p["seq"] / "calibration.toml",
                                             "matrix = [[380.0", "matrix = [[nan"),
                        TRACK, ["calibration.toml", "matrix"]),
    "calibration_negative_focal": (lambda p: replace_in(p["seq"] / "calibration.toml",
                                                        "matrix = [[380.0", "matrix = [[-380.0"),
                                   TRACK, ["calibration.toml", "[C1]", "focal lengths"]),
    "camera_folder_missing": (lambda p: _one(p["seq"], "C2").rename(p["tmp"] / "C2"), TRACK,
                              ["images", "'C2'"]),
    "extra_camera_folder": (lambda p: _one(p["seq"], "C9").mkdir(), TRACK, ["'C9'"]),
    "frame_number_gap": (lambda p: (_one(p["seq"], "C2") / "000002.png").unlink(), TRACK,
                         ["images/C2", "frame number 2"]),
    "frame_number_twice": (lambda p: shutil.copy(_one(p["seq"], "C2") / "000002.png",
                                                 _one(p["seq"], "C2") / "2.png"),
                           TRACK, ["images/C2", "frame number 2 appears twice"]),
    "unnumbered_image": (lambda p: shutil.copy(_one(p["seq"], "C1") / "000002.png",
                                               _one(p["seq"], "C1") / "background.png"),
                         TRACK, ["images/C1", "background.png"]),
    "frame_counts_differ": (lambda p: (_one(p["seq"], "C3") / "000023.png").unlink(), TRACK,
                            ["frame counts differ", "C3 23"]),
    "corrupt_image": (lambda p: (_one(p["seq"], "C1") / "000000.png").write_bytes(b"nope"),
                      TRACK, ["C1/000000.png", "unreadable image"]),
    "image_of_wrong_size": (lambda p: cv2.imwrite(str(_one(p["seq"], "C1") / "000000.png"),
                                                  np.zeros((100, 100, 3), np.uint8)),
                            TRACK, ["C1/000000.png", "calibrated for 320x240"]),
    # ------------------------------------------------------------------------ ground truth
    "groundtruth_empty": (lambda p: (p["seq"] / "groundtruth.npz").write_bytes(b""), TRACK,
                          ["groundtruth.npz", "not a readable .npz file", "empty"]),
    "groundtruth_truncated": (lambda p: (p["seq"] / "groundtruth.npz").write_bytes(
        (p["seq"] / "groundtruth.npz").read_bytes()[:3000]), TRACK,
        ["groundtruth.npz", "not a readable .npz file"]),
    "groundtruth_random_bytes": (lambda p: (p["seq"] / "groundtruth.npz").write_bytes(
        np.random.default_rng(0).bytes(500)), TRACK, ["groundtruth.npz", "not a readable"]),
    "groundtruth_pickled": (lambda p: npz_of(p["seq"] / "groundtruth.npz",
                                             joints=np.array([None, 1], dtype=object)),
                            TRACK, ["groundtruth.npz", "pickled"]),
    "groundtruth_without_joints": (lambda p: npz_of(p["seq"] / "groundtruth.npz",
                                                    points=_joints(24)),
                                   TRACK, ["groundtruth.npz", "missing array 'joints'"]),
    "groundtruth_wrong_shape": (lambda p: npz_of(p["seq"] / "groundtruth.npz",
                                                 joints=np.zeros((24, 14, 3))),
                                TRACK, ["groundtruth.npz", "(T, 15, 3)"]),
    "groundtruth_frame_count": (lambda p: change_groundtruth(
        p["seq"], lambda a: a.update(joints=a["joints"][:20], valid=a["valid"][:20])), TRACK,
        ["groundtruth.npz", "20 frames of ground truth"]),
    "groundtruth_millimetres_as_metres": (lambda p: change_groundtruth(
        p["seq"], lambda a: a.update(joints=1000 * a["joints"])), TRACK,
        ["groundtruth.npz", "m tall", 'units = "mm"']),
    "metre_data_said_cm": (lambda p: replace_in(p["seq"] / SEQ_TOML, 'units = "m"',
                                                'units = "cm"'),
                           TRACK, ["groundtruth.npz", "0.0187 m tall", 'units = "m"']),
    "joints_in_reversed_order": (lambda p: change_groundtruth(
        p["seq"], lambda a: a.update(joints=a["joints"][:, ::-1])), TRACK,
        ["groundtruth.npz", "pelvis", "order"]),
    "head_below_ankles": (lambda p: change_groundtruth(
        p["seq"], lambda a: a.update(joints=a["joints"] * [1, 1, -1] + [0, 0, 2])), TRACK,
        ["groundtruth.npz", "head is below the ankles"]),
    "z_up_data_said_y_up": (lambda p: replace_in(p["seq"] / SEQ_TOML, 'up_axis = "z"',
                                                 'up_axis = "y"'),
                            TRACK, ["groundtruth.npz", "up_axis"]),
    # --------------------------------------------------------------- cameras and the subject
    "inverted_extrinsics": (lambda p: change_cameras(
        p["seq"], lambda cams: [cams[0], inverted(cams[1]), cams[2]]), TRACK,
        ["calibration.toml", "['C2']", "inverted"]),
    "camera_facing_away": (lambda p: change_cameras(
        p["seq"], lambda cams: [turned_away(cams[0]), *cams[1:]]), TRACK,
        ["calibration.toml", "'C1'", "behind"]),
    "subject_outside_every_view": (lambda p: change_cameras(
        p["seq"], lambda cams: [off_image(c) for c in cams]), TRACK,
        ["calibration.toml", "no joint"]),
    "translations_in_millimetres": (lambda p: change_cameras(
        p["seq"], lambda cams: [in_millimetres(c) for c in cams]), TRACK,
        ["calibration.toml", "m apart or from the origin", "millimetres for metres"]),
    # ---------------------------------------------------------------------- sequence.toml
    "sequence_toml_not_toml": (lambda p: append(p["seq"] / SEQ_TOML, "fps = [\n"), TRACK,
                               ["sequence.toml", "not a valid TOML"]),
    "negative_fps": (lambda p: replace_in(p["seq"] / SEQ_TOML, "fps = 60.0", "fps = -3"),
                     TRACK, ["sequence.toml", "fps"]),
    "unknown_units": (lambda p: replace_in(p["seq"] / SEQ_TOML, 'units = "m"',
                                           'units = "inch"'),
                      TRACK, ["sequence.toml", "units"]),
    "stature_a_word": (lambda p: replace_in(p["seq"] / SEQ_TOML, "stature_m = 1.8732",
                                            'stature_m = "tall"'),
                       TRACK, ["sequence.toml", "stature_m", "'tall'"]),
    "stature_negative": (lambda p: replace_in(p["seq"] / SEQ_TOML, "stature_m = 1.8732",
                                              "stature_m = -1"),
                         TRACK, ["sequence.toml", "stature_m", "-1"]),
    "radii_one_number": (lambda p: append(p["seq"] / SEQ_TOML, "[body.radii]\ntorso = [0.1]\n"),
                         TRACK, ["sequence.toml", "[body.radii] torso"]),
    "length_negative": (lambda p: append(p["seq"] / SEQ_TOML,
                                         "[body.lengths]\nl_thigh = -0.4\n"),
                        TRACK, ["sequence.toml", "[body.lengths] l_thigh"]),
    "image_scale_above_one": (lambda p: replace_in(p["seq"] / SEQ_TOML, "fps = 60.0",
                                                   "fps = 60.0\nimage_scale = 2"),
                              TRACK, ["sequence.toml", "image_scale"]),
    # ---------------------------------------------------------------------- configuration
    "survival_above_one": (lambda p: p["config"].write_text("survival = 1.5\n" + QUICK), TRACK,
                           ["quick.toml", "survival", "1.5"]),
    "dynamics_nan": (lambda p: append(p["config"], "[dynamics]\nknee_rad = nan\n"), TRACK,
                     ["quick.toml", "knee_rad", "[dynamics]"]),
    "features_infinite": (lambda p: append(p["config"], "[features]\nmax_distance_px = inf\n"),
                          TRACK, ["quick.toml", "max_distance_px"]),
    "sigma_negative": (lambda p: replace_in(p["config"], "edge_points = 40",
                                            "edge_points = 40\nsigma_z_px = -3"),
                       TRACK, ["quick.toml", "sigma_z_px", "[chamfer]"]),
    "alpha_above_one": (lambda p: append(p["config"], "[endeffectors]\nalpha_a = 2.0\n"),
                        TRACK, ["quick.toml", "alpha_a"]),
    "no_background_frames": (lambda p: append(p["config"],
                                              "[features]\nbackground_frames = 0\n"),
                             TRACK, ["quick.toml", "background_frames"]),
    "silhouette_band_zero": (lambda p: append(p["config"], "[silhouette]\nband_px = 0\n"),
                             TRACK, ["quick.toml", "band_px", "[silhouette]"]),
    "min_confidence_above_one": (lambda p: append(p["config"],
                                                  "[keypoints]\nmin_confidence = 1.5\n"),
                                 TRACK, ["quick.toml", "min_confidence"]),
    "negative_seed_in_config": (lambda p: p["config"].write_text("seed = -1\n" + QUICK), TRACK,
                                ["quick.toml", "seed"]),
    "unknown_method": (lambda p: p["config"].write_text('method = "kalman"\n' + QUICK), TRACK,
                       ["quick.toml", "method"]),
    "unknown_resampling": (lambda p: p["config"].write_text('resample = "magic"\n' + QUICK),
                           TRACK, ["quick.toml", "resample"]),
    "unknown_key": (lambda p: p["config"].write_text("partcles = 100\n"), TRACK,
                    ["quick.toml", "partcles"]),
    "wrong_type": (lambda p: p["config"].write_text('particles = "many"\n'), TRACK,
                   ["quick.toml", "particles"]),
    "config_not_toml": (lambda p: p["config"].write_text("particles = \n"), TRACK,
                        ["quick.toml", "not valid TOML"]),
    "config_is_a_folder": (lambda p: (p["config"].unlink(), p["config"].mkdir()), TRACK,
                           ["quick.toml", "is a folder"]),
    "config_missing": (lambda p: p["config"].unlink(), TRACK, ["quick.toml", "does not exist"]),
    # --------------------------------------------------------------------- command line
    "negative_particles": (None, [*TRACK, "--particles", "-5"], ["--particles", "'-5'"]),
    "zero_layers": (None, [*TRACK, "--layers", "0"], ["--layers", "'0'"]),
    "negative_seed": (None, [*TRACK, "--seed", "-1"], ["--seed", "'-1'"]),
    "particles_a_word": (None, [*TRACK, "--particles", "many"], ["--particles", "'many'"]),
    "unknown_method_option": (None, [*TRACK, "--method", "kalman"], ["--method", "kalman"]),
    "one_frame": (None, [*TRACK[:-3], "--frames", "5:6"], ["--frames", "at least 2"]),
    "frames_past_the_end": (None, [*TRACK[:-3], "--frames", "2:500"],
                            ["--frames 2:500", "frames (0 to", "2: takes every frame from 2"]),
    "frames_after_the_end": (None, [*TRACK[:-3], "--frames", "500:600"],
                             ["--frames 500:600", "frames (0 to", "the last frame is"]),
    "frames_not_a_range": (None, [*TRACK[:-3], "--frames", "a:b"], ["--frames", "A:B"]),
    "synth_zero_frames": (None, ["synth", "--out", "{out}", "--frames", "0"], ["--frames", "'0'"]),
    "synth_zero_cameras": (None, ["synth", "--out", "{out}", "--cameras", "0"], ["--cameras"]),
    "synth_bad_size": (None, ["synth", "--out", "{out}", "--size", "0x0"], ["--size"]),
    "synth_unknown_style": (None, ["synth", "--out", "{out}", "--style", "moonwalk"],
                            ["--style", "moonwalk", "stooped"]),
    "synth_style_of_mocap": (None, ["synth", "--out", "{out}", "--style", "brisk", "--motion",
                                    "{tmp}/walk.bvh"], ["--style brisk", "--motion"]),
    "prior_truncated": (lambda p: (p["tmp"] / "prior.npz").write_bytes(
        (p["seq"] / "groundtruth.npz").read_bytes()[:2000]),
        [*TRACK, "--prior", "{tmp}/prior.npz"], ["prior.npz", "not a readable .npz file"]),
    "prior_random_bytes": (lambda p: (p["tmp"] / "prior.npz").write_bytes(
        np.random.default_rng(1).bytes(2000)),
        [*TRACK, "--prior", "{tmp}/prior.npz"], ["prior.npz", "not a readable .npz file"]),
    "prior_missing": (None, [*TRACK, "--prior", "{tmp}/none.npz"], ["none.npz", "no such"]),
    "appearance_not_a_model": (lambda p: shutil.copy(p["seq"] / "groundtruth.npz",
                                                     p["tmp"] / "appearance.npz"),
                               [*TRACK, "--method", "ee", "--appearance",
                                "{tmp}/appearance.npz"], ["appearance.npz"]),
    "keypoints_missing": (None, [*TRACK, "--keypoints", "{tmp}/kp.npz"], ["kp.npz"]),
    "keypoints_garbage": (lambda p: (p["seq"] / "keypoints2d.npz").write_bytes(b"x" * 300),
                          TRACK, ["keypoints2d.npz", "not a readable .npz file"]),
    # ------------------------------------------------------------------------- evaluate
    "evaluate_no_output": (None, EVALUATE, ["run/joints.npz", "does not exist"]),
    "evaluate_without_frames": (lambda p: output_folder(p, joints=_joints()), EVALUATE,
                                ["joints.npz", "'frames'"]),
    "evaluate_truncated": (lambda p: (output_folder(p, joints=_joints(), frames=np.arange(3)),
                                      (p["tmp"] / "run" / "joints.npz").write_bytes(b"PK\x03")),
                           EVALUATE, ["joints.npz", "not a readable .npz file"]),
    "evaluate_frames_beyond_sequence": (lambda p: output_folder(
        p, joints=_joints(), frames=np.array([0, 1, 1000])), EVALUATE, ["1000", "24"]),
    "evaluate_joints_wrong_shape": (lambda p: output_folder(
        p, joints=np.zeros((3, 14, 3)), frames=np.arange(3)), EVALUATE, ["joints.npz", "(3, 14"]),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_is_one_line_naming_the_problem(case, paths, capsys):
    setup, args, fragments = CASES[case]
    if setup is not None:
        setup(paths)
    code, line = run(args, paths, capsys)
    assert code == 2, line
    assert line.startswith("eetrack ") and ": error: " in line, line
    assert "allow_pickle" not in line and "internal error" not in line, line
    for fragment in fragments:
        assert fragment.format(**paths) in line, (fragment, line)


@pytest.mark.parametrize("option", ["--prior", "--appearance"])
def test_a_missing_model_is_refused_before_the_detection(option, paths, capsys, monkeypatch):
    """A run that would detect keypoints first checks its model files."""
    monkeypatch.setattr("eetrack.pipeline.run.needs_detection", lambda *a: True)
    monkeypatch.setattr("eetrack.pipeline.run._detected",
                        lambda *a: pytest.fail("detected before the model was checked"))
    code, line = run([*TRACK, option, "{tmp}/none.npz"], paths, capsys)
    assert code == 2 and "none.npz" in line and "no such" in line, line


def test_a_camera_behind_the_start_pose_is_named(paths, capsys):
    """--init auto: a calibration that puts the subject behind a camera stops the run."""
    import dataclasses

    import numpy as np

    from eetrack.io.calibration import read_calibration_toml, write_calibration_toml
    from eetrack.io.keypoints import KEYPOINTS_FILE, save_keypoints
    from eetrack.io.sequence import SequenceFolder
    from tests.simulated_keypoints import simulated_keypoints

    seq = paths["seq"]
    with SequenceFolder.open(seq) as s:
        cameras, truth = s.cameras, s.groundtruth.joints
    save_keypoints(seq / KEYPOINTS_FILE, simulated_keypoints(cameras, truth,
                                                             np.random.default_rng(1)))
    cameras = read_calibration_toml(seq / "calibration.toml")
    cameras[1] = dataclasses.replace(cameras[1], t=np.array([30.0, 20.0, -5.0]))
    write_calibration_toml(seq / "calibration.toml", cameras)
    (seq / "groundtruth.npz").unlink()  # its own checks would name the camera first
    code, line = run([*TRACK, "--init", "auto"], paths, capsys)
    assert code == 2 and f"camera {cameras[1].name!r} has the subject behind it" in line, line
    assert "start pose" in line


# ------------------------------------------------------------------------- the top level
def _raising(error):
    def track(*args, **kwargs):
        raise error
    return track


@pytest.mark.parametrize(("error", "code", "expected"), [
    (KeyboardInterrupt(), 130, "eetrack: interrupted"),
    (RuntimeError("boom"), 2, "eetrack track: error: internal error: RuntimeError: boom (run "
                              "with --debug for the traceback)"),
    (PermissionError(13, "Permission denied", "/data/seq/images/C1/000003.png"), 2,
     "eetrack track: error: /data/seq/images/C1/000003.png: Permission denied"),
])
def test_interruptions_and_unexpected_errors_are_one_line(error, code, expected, paths, capsys,
                                                         monkeypatch):
    monkeypatch.setattr("eetrack.pipeline.run.track", _raising(error))
    assert run(TRACK, paths, capsys) == (code, expected)
    assert not paths["out"].exists()


def test_debug_shows_the_traceback(paths, monkeypatch):
    monkeypatch.setattr("eetrack.pipeline.run.track", _raising(RuntimeError("boom")))
    with pytest.raises(RuntimeError, match="boom"):
        main(["--debug", *(a.format(**paths) for a in TRACK)])


def test_a_plausible_doubt_is_a_one_line_warning(paths, capsys):
    """A [body] stature_m far from the measured one may be right: a warning, and it tracks."""
    replace_in(paths["seq"] / SEQ_TOML, "stature_m = 1.8732", "stature_m = 1.3")
    with pytest.warns(UserWarning, match=r"groundtruth.npz: frame 0: the ground truth measures "
                                         r"1.87 m but sequence.toml \[body\] stature_m = 1.3"):
        assert main([a.format(**paths) for a in TRACK]) == 0
    assert json.loads((paths["out"] / "report.json").read_text())["status"] == "complete"


# ------------------------------------------------------------- cameras of different sizes
@pytest.mark.parametrize("method", ["apf", "ee"])
def test_cameras_of_different_image_sizes_track(method, paths, capsys):
    """One camera at half the resolution, correctly calibrated: tracks, with figures."""
    cameras = read_calibration_toml(paths["seq"] / "calibration.toml")
    small = cameras[2].scaled(0.5)
    for image in sorted((paths["seq"] / "images" / small.name).iterdir()):
        cv2.imwrite(str(image), cv2.resize(cv2.imread(str(image)), small.size,
                                           interpolation=cv2.INTER_AREA))
    write_calibration_toml(paths["seq"] / "calibration.toml", [*cameras[:2], small])
    args = [a.format(**paths) for a in TRACK[:-1]] + ["--method", method]
    assert main(args) == 0, capsys.readouterr().err
    report = json.loads((paths["out"] / "report.json").read_text())
    assert report["status"] == "complete" and report["mean_error_mm"] < 150
    assert len(list((paths["out"] / "overlays").glob("*.png"))) >= 1
    assert main(["evaluate", str(paths["out"]), str(paths["seq"])]) == 0
