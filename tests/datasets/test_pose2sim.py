"""The Pose2Sim project import and a short automatic run on the real balancing trial."""

import json
import shutil
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import pytest

from eetrack.cli import main
from eetrack.datasets.pose2sim import Pose2SimError, import_pose2sim, joints_from_trc
from eetrack.io.keypoints import to_joints15
from eetrack.io.sequence import SequenceFolder

#: cam01 and cam02 decode 8 columns narrower than calibrated (PROVENANCE.md): padded, with a warning
pytestmark = pytest.mark.filterwarnings("ignore:.*decodes as 1080x1920:UserWarning")


def _project(data, root):
    """A Pose2Sim trial folder of symlinks to the shared data."""
    for sub in ("calibration", "videos", "pose", "pose-3d"):
        (root / sub).mkdir(parents=True)
    (root / "calibration" / "Calib.qca.txt").symlink_to(data / "calibration" / "Calib.qca.txt")
    for video in sorted((data / "videos").glob("*.mp4")):
        (root / "videos" / video.name).symlink_to(video)
    for folder in sorted((data / "reference" / "openpose-2d").iterdir()):
        (root / "pose" / folder.name).symlink_to(folder)
    for trc in sorted((data / "reference").glob("*.trc")):
        (root / "pose-3d" / trc.name).symlink_to(trc)
    return root


@pytest.fixture
def project(shared_data, tmp_path):
    return _project(shared_data / "pose2sim-balancing", tmp_path / "project")


def _independent_projection(qca, points):
    """Pixels of world points (N, 3) per camera, from the XML by PROVENANCE.md's formulas."""
    out = {}
    for cam in ET.parse(qca).getroot().iter("camera"):
        tr, intr = cam.find("transform").attrib, cam.find("intrinsic").attrib
        fov = cam.find("fov_video").attrib
        M = np.array([[float(tr[f"r{i}{j}"]) for j in (1, 2, 3)] for i in (1, 2, 3)])
        C = np.array([float(tr[k]) for k in "xyz"]) / 1000.0
        R = np.diag([1.0, -1.0, -1.0]) @ M  # Rx(pi) @ M
        t = -R @ C
        x = points @ R.T + t
        xn, yn = x[:, 0] / x[:, 2], x[:, 1] / x[:, 2]
        k1, k2 = float(intr["radialDistortion1"]), float(intr["radialDistortion2"])
        p1, p2 = float(intr["tangentalDistortion1"]), float(intr["tangentalDistortion2"])
        r2 = xn**2 + yn**2
        radial = 1 + k1 * r2 + k2 * r2**2
        xd = xn * radial + 2 * p1 * xn * yn + p2 * (r2 + 2 * xn**2)
        yd = yn * radial + p1 * (r2 + 2 * yn**2) + 2 * p2 * xn * yn
        fx, fy = float(intr["focalLengthU"]) / 64, float(intr["focalLengthV"]) / 64
        cx = float(intr["centerPointU"]) / 64 - float(fov["left"])
        cy = float(intr["centerPointV"]) / 64 - float(fov["top"])
        out[cam.attrib["serial"]] = np.stack([fx * xd + cx, fy * yd + cy], axis=1)
    return out


def test_import_matches_an_independent_conversion(project, tmp_path):
    seq_path = import_pose2sim(project, tmp_path / "seq", link=True)
    reference, _ = joints_from_trc(next((project / "pose-3d").glob("*filt*.trc")))
    points = reference[::10].reshape(-1, 3)
    expected = _independent_projection(project / "calibration" / "Calib.qca.txt", points)
    with SequenceFolder.open(seq_path) as seq:
        assert seq.camera_names == ["cam01", "cam02", "cam03", "cam04"]
        assert seq.groundtruth is None  # the reference is not made ground truth unasked
        assert seq.keypoints.layout == "body_25b" and seq.keypoints.n_frames == seq.n_frames
        for cam in seq.cameras:
            px = cam.project(points)
            assert np.abs(px - expected[cam.name]).max() < 1.0, cam.name
    assert (seq_path / "reference").is_dir()


def test_the_reference_projects_onto_the_detections(project, tmp_path):
    """Axes of the TRC reference: its joints project onto OpenPose's 2D keypoints."""
    seq_path = import_pose2sim(project, tmp_path / "seq", link=True, as_groundtruth=True,
                               image_scale=0.5)
    with SequenceFolder.open(seq_path) as seq:
        xy, conf = to_joints15(seq.keypoints)
        gt = seq.groundtruth
        for c, cam in enumerate(seq.cameras):
            best = conf[50, c].mean(axis=-1).argmax()
            d = np.linalg.norm(cam.project(gt.joints[50]) - xy[50, c, best], axis=-1)
            assert np.nanmedian(d) < 15.0, cam.name  # pixels at half resolution


def test_bad_projects_are_refused(project, tmp_path):
    (project / "videos" / "cam04.mp4").unlink()
    with pytest.raises(Pose2SimError, match="3 videos for the 4 cameras"):
        import_pose2sim(project, tmp_path / "seq", link=True)
    shutil.rmtree(project / "calibration")
    (project / "calibration").mkdir()
    code = main(["import", "pose2sim", str(project), "--out", str(tmp_path / "seq2")])
    assert code == 2


def test_calibration_named_as_the_refusal_lists_it(project, shared_data, tmp_path):
    """Two calibration files: the refusal lists their names, and a name it gave is taken."""
    charuco = "Calib_scene_charuco_pose2sim.toml"
    (project / "calibration" / charuco).symlink_to(
        shared_data / "pose2sim-balancing" / "calibration" / charuco)
    with pytest.raises(Pose2SimError, match=f"found \\['Calib.qca.txt', '{charuco}'\\]"):
        import_pose2sim(project, tmp_path / "seq", link=True)
    seq = import_pose2sim(project, tmp_path / "seq", calibration=Path("Calib.qca.txt"), link=True)
    with SequenceFolder.open(seq) as opened:
        assert opened.camera_names == ["cam01", "cam02", "cam03", "cam04"]


def test_automatic_run_on_the_real_video(project, tmp_path):
    """Five frames tracked with no ground truth, scored against Pose2Sim's 3D result."""
    seq_path = import_pose2sim(project, tmp_path / "seq", link=True, as_groundtruth=True,
                               image_scale=0.5, stature_m=1.72)
    out = tmp_path / "run"
    config = tmp_path / "quick.toml"
    config.write_text('init = "auto"\nparticles = 200\nlayers = 5\n')
    assert main(["track", str(seq_path), "--out", str(out), "--frames", "0:5", "--config",
                 str(config), "--no-figures"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "complete" and report["start"]["mode"] == "auto"
    assert report["mean_error_mm"] < 60.0
    assert report["per_joint_error_mm"]["thorax"] < 60.0


def _short_video(path, fps, n=3):
    """A few frames of grey at ``fps`` (the import reads only the container's frame rate)."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (64, 48))
    for _ in range(n):
        writer.write(np.full((48, 64, 3), 128, np.uint8))
    writer.release()


def test_frame_rate_comes_from_the_videos(project, tmp_path):
    for video in (project / "videos").glob("*.mp4"):
        video.unlink()
        _short_video(video, 30.0)
    with pytest.warns(UserWarning) as caught:
        seq = import_pose2sim(project, tmp_path / "seq", link=True)
    messages = [str(w.message) for w in caught]
    assert any("DataRate 60 but the sequence's frame rate is 30" in m for m in messages)
    assert any("keypoints of 100 frames, but the videos report" in m for m in messages)
    assert tomllib.loads((seq / "sequence.toml").read_text())["fps"] == 30.0
    with pytest.warns(UserWarning) as caught:  # --fps is the user's word
        seq = import_pose2sim(project, tmp_path / "seq25", link=True, fps=25.0)
    assert any("DataRate 60 but the sequence's frame rate is 25" in str(w.message)
               for w in caught)
    assert tomllib.loads((seq / "sequence.toml").read_text())["fps"] == 25.0
    _short_video(project / "videos" / "cam03.mp4", 25.0)
    with pytest.raises(Pose2SimError, match=r"frame rates differ.*pass --fps"):
        import_pose2sim(project, tmp_path / "seq2", link=True)
    assert not (tmp_path / "seq2").exists()


def test_a_failed_import_leaves_no_folder(project, tmp_path, capsys):
    broken = tmp_path / "cam02_json"
    shutil.copytree(project / "pose" / "cam02_json", broken)
    first = sorted(broken.glob("*.json"))[5]
    first.write_text("{not json")
    (project / "pose" / "cam02_json").unlink()
    (project / "pose" / "cam02_json").symlink_to(broken)
    (tmp_path / "seq").mkdir()  # an empty folder may be given as --out
    assert main(["import", "pose2sim", str(project), "--out", str(tmp_path / "seq"),
                 "--link"]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cam02_json", "project", "seq"]
    assert not any((tmp_path / "seq").iterdir())  # nothing half-written, the retry can go on
    first.write_text(first.with_name(sorted(broken.glob("*.json"))[6].name).read_text())
    capsys.readouterr()
    assert main(["import", "pose2sim", str(project), "--out", str(tmp_path / "seq"),
                 "--link"]) == 0
    assert (tmp_path / "seq" / "sequence.toml").is_file()
    said = capsys.readouterr().out  # what was found, in one line
    assert "4 cameras (cam01, cam02, cam03, cam04)" in said and "frames at 60 fps" in said
    assert "the keypoints of its pose/ JSON" in said and "3D result in reference/" in said


def test_a_stature_in_centimetres_is_refused_before_anything_is_written(project, tmp_path):
    with pytest.raises(Pose2SimError, match="height in metres"):
        import_pose2sim(project, tmp_path / "seq", link=True, stature_m=172.0)
    assert not (tmp_path / "seq").exists()
