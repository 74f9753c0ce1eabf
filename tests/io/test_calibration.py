"""Calibration readers/writers (TOML, HumanEva .cal, Qualisys .qca) and the TRC reader."""

import tomllib

import cv2
import numpy as np
import pytest

from eetrack.geometry.cameras import Camera
from eetrack.io.calibration import (
    CalibrationError,
    calibration_format,
    read_calibration,
    read_calibration_toml,
    read_humaneva_cal,
    read_qualisys_qca,
    write_calibration_toml,
    write_pose2sim_toml,
)
from eetrack.io.tomlfile import format_toml
from eetrack.io.trc import TRCError, read_trc, write_trc

POSE2SIM = "pose2sim-balancing"
CHARUCO = "calibration/Calib_scene_charuco_pose2sim.toml"
QCA = "calibration/Calib.qca.txt"
TRC = "reference/S00_P00_T01_BalancingTrial_0-100.trc"

# HumanEva S1 C1 (FORMAT.md section 9): fc, cc, alpha, kc, Rc row-major, Tc (mm)
HUMANEVA_C1 = [765.789418, 765.330306, 299.773675, 232.347455, 0.0,
               -0.289415, 0.105962, -0.001358, 0.001130, 0.0,
               -0.143362, 0.989627, 0.009217, 0.167173, 0.033395, -0.985362,
               -0.975449, -0.139723, -0.170226,
               -88.085494, 804.781346, 4315.339452]


def random_cameras(rng, n=3, skew=0.0):
    cams = []
    for i in range(n):
        K = np.array([[rng.uniform(500, 1500), skew, rng.uniform(300, 340)],
                      [0.0, rng.uniform(500, 1500), rng.uniform(220, 260)], [0.0, 0.0, 1.0]])
        dist = rng.normal(scale=[0.1, 0.05, 1e-3, 1e-3, 0.01])
        cams.append(Camera.from_rvec(f"cam_{i}", (640, 480), K, dist, rng.normal(size=3),
                                     rng.normal(size=3)))
    return cams


def assert_same_cameras(a, b, atol=1e-11, rtol=1e-11):
    """Equal cameras; written files keep 12 significant digits (rtol)."""
    assert [c.name for c in a] == [c.name for c in b]
    for x, y in zip(a, b, strict=True):
        assert x.size == y.size
        for attr in ("K", "dist", "R", "t"):
            np.testing.assert_allclose(getattr(x, attr), getattr(y, attr), rtol=rtol, atol=atol)


# ------------------------------------------------------------------------------------ TOML
@pytest.mark.parametrize("skew", [0.0, 2.5])
def test_toml_round_trip(tmp_path, skew):
    cams = random_cameras(np.random.default_rng(1), skew=skew)
    path = tmp_path / "calibration.toml"
    write_calibration_toml(path, cams)
    assert_same_cameras(read_calibration_toml(path), cams)
    table = tomllib.loads(path.read_text())["cam_1"]
    assert table["fisheye"] is False
    assert table["size"] == [640, 480]
    np.testing.assert_allclose(table["rotation"], cams[1].rvec, rtol=1e-11, atol=1e-12)


def test_format_toml_round_trips_nested_values():
    data = {"fps": 59.94, "name": 'a "quoted" \\ name', "flag": True, "n": 3,
            "body": {"height_m": 1.72, "list": [[1.0, 2.0], [3.0, 1e-17]],
                     "inner": {"x": -0.1}}, "cam 1": {"size": [1, 2]}}
    assert tomllib.loads(format_toml(data)) == data
    with pytest.raises(ValueError, match="non-finite"):
        format_toml({"x": float("nan")})


def test_project_agrees_with_opencv():
    rng = np.random.default_rng(2)
    for cam in random_cameras(rng, n=4):
        points = cam.centre + (rng.normal(size=(200, 3)) * [0.4, 0.3, 0.2]
                               + [0.0, 0.0, 3.0]) @ cam.R  # in front of the camera
        ours = cam.project(points)
        theirs = cv2.projectPoints(points, cam.rvec, cam.t, cam.K, cam.dist)[0].reshape(-1, 2)
        np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-6)


def test_metadata_is_written_and_ignored_by_the_reader(tmp_path):
    cams = random_cameras(np.random.default_rng(2))
    path = tmp_path / "calibration.toml"
    meta = {"method": "board", "rms_px": 0.12, "rms_camera_px": {"cam_0": 0.1}}
    write_calibration_toml(path, cams, meta)
    assert tomllib.loads(path.read_text())["metadata"] == meta
    assert_same_cameras(read_calibration_toml(path), cams)
    with pytest.raises(CalibrationError, match="would be read as a camera"):
        write_calibration_toml(path, cams, {"size": 3})


def test_pose2sim_writer_layout_and_round_trip(tmp_path, shared_data):
    cams = [Camera(c.name, c.size, c.K, [*c.dist[:4], 0.0], c.R, c.t)
            for c in random_cameras(np.random.default_rng(3))]
    path = tmp_path / "Calib_board.toml"
    write_pose2sim_toml(path, cams, error_px=0.25)
    data = tomllib.loads(path.read_text())
    assert data["metadata"] == {"adjusted": False, "error": 0.25}
    assert data["cam_0"]["size"] == [640.0, 480.0] and len(data["cam_0"]["distortions"]) == 4
    assert_same_cameras(read_calibration_toml(path), cams)
    # the same tables and keys as a calibration Pose2Sim wrote itself
    real = tomllib.loads((shared_data / POSE2SIM / CHARUCO).read_text())
    assert set(data["cam_0"]) == set(next(iter(real.values())))
    assert set(data["metadata"]) == set(real["metadata"])
    with pytest.raises(CalibrationError, match=r"k3 = 0\.01"):
        write_pose2sim_toml(path, [Camera("a", (9, 9), np.eye(3), [0, 0, 0, 0, 0.01])])


@pytest.mark.parametrize("name, given, expected", [
    ("calibration.toml", None, "eetrack"), ("Calib_board.toml", None, "pose2sim"),
    ("calibration.toml", "pose2sim", "pose2sim"), ("x.txt", "eetrack", "eetrack")])
def test_calibration_format(name, given, expected):
    assert calibration_format(name, given) == expected


def test_calibration_format_errors():
    with pytest.raises(CalibrationError, match=r"written as \.toml"):
        calibration_format("calib.qca.txt")
    with pytest.raises(CalibrationError, match="unknown calibration format 'opencv'"):
        calibration_format("a.toml", "opencv")


def test_real_charuco_toml(shared_data):
    cams = read_calibration_toml(shared_data / POSE2SIM / CHARUCO)  # has a [metadata] table
    assert [c.name for c in cams] == [f"int_cam0{i}_img" for i in range(1, 5)]
    assert all(c.size == (1088, 1920) for c in cams)  # stored as floats in the file
    np.testing.assert_allclose(cams[0].K[0, 0], 1671.5012042021037)
    np.testing.assert_allclose(cams[3].t, [0.5111616284766533, 0.11254959801153527,
                                           4.410359951259428])
    assert cams[0].dist[4] == 0.0


def write_camera_toml(path, **changes):
    table = {"name": "c", "size": [640, 480],
             "matrix": [[800.0, 0.0, 320.0], [0.0, 800.0, 240.0], [0.0, 0.0, 1.0]],
             "distortions": [0.0, 0.0, 0.0, 0.0], "rotation": [0.0, 0.0, 0.0],
             "translation": [0.0, 0.0, 3.0], "fisheye": False}
    table.update(changes)
    table = {k: v for k, v in table.items() if v is not None}
    text = format_toml({"cam_1": table, "metadata": {"adjusted": False}})
    path.write_text(text.replace("12345.0", "nan"))  # format_toml refuses NaN: write it here
    return path


@pytest.mark.parametrize(("changes", "message"), [
    ({"matrix": [[800.0, 0.0, 320.0], [0.0, 800.0, 240.0]]}, r"matrix must have shape \(3, 3\)"),
    ({"translation": [0.0, 12345.0, 3.0]}, "translation contains non-finite"),
    ({"rotation": None}, "missing key.*rotation"),
    ({"fisheye": True}, "fisheye = true is not supported"),
    ({"distortions": [0.1, 0.2, 0.3]}, r"distortions must have shape \(4,\) or \(5,\)"),
    ({"size": [640.5, 480]}, "size must be two positive integers"),
    ({"matrix": [[800.0, 0.0, 320.0], [0.0, 800.0, 240.0], [0.0, 1.0, 1.0]]}, r"\[0, 0, 1\]"),
    ({"matrix": "eye"}, "matrix must be numbers"),
])
def test_toml_errors_name_file_and_camera(tmp_path, changes, message):
    path = write_camera_toml(tmp_path / "bad.toml", **changes)
    with pytest.raises(CalibrationError, match=message) as info:
        read_calibration_toml(path)
    assert str(path) in str(info.value) and "[cam_1]" in str(info.value)


def test_a_misspelt_camera_key_is_a_warning_naming_it(tmp_path):
    """``fishye = true`` would keep the default pinhole silently: the reader says so."""
    path = write_camera_toml(tmp_path / "typo.toml", fishye=True)
    with pytest.warns(UserWarning, match=r"camera \[cam_1\]: unknown key\(s\) \['fishye'\]"):
        cameras = read_calibration_toml(path)
    assert len(cameras) == 1
    read_calibration_toml(write_camera_toml(tmp_path / "good.toml"))  # no warning: known keys


def test_toml_file_level_errors(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[cam_1\nmatrix = 3")
    with pytest.raises(CalibrationError, match=r"broken\.toml: not a valid TOML"):
        read_calibration_toml(path)
    path.write_text("[metadata]\nerror = 0.0\n")
    with pytest.raises(CalibrationError, match="no camera table"):
        read_calibration_toml(path)
    good = read_calibration_toml(write_camera_toml(tmp_path / "good.toml"))
    with pytest.raises(CalibrationError, match="duplicate camera names"):
        write_calibration_toml(tmp_path / "dup.toml", good * 2)


# -------------------------------------------------------------------------------- HumanEva
def write_cal(path, values):
    path.write_text("".join(f"{v:f} \n" for v in values))  # one per line, as the toolbox
    return path


def test_humaneva_cal_from_format_numbers(tmp_path):
    cam = read_humaneva_cal(write_cal(tmp_path / "C1.cal", HUMANEVA_C1))
    assert cam.name == "C1" and cam.size == (640, 480)
    np.testing.assert_allclose(cam.K, [[765.789418, 0.0, 299.773675],
                                       [0.0, 765.330306, 232.347455], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(cam.dist, [-0.289415, 0.105962, -0.001358, 0.001130, 0.0])
    np.testing.assert_allclose(cam.t, [-0.088085494, 0.804781346, 4.315339452])
    # FORMAT.md: centre (4062.2, 663.2, 1528.4) mm; the 6-digit rotation is re-orthonormalised
    np.testing.assert_allclose(cam.centre * 1000, [4062.2, 663.2, 1528.4], atol=0.1)
    np.testing.assert_allclose(cam.R, np.reshape(HUMANEVA_C1[10:19], (3, 3)), atol=2e-6)
    assert read_calibration(tmp_path / "C1.cal")[0].name == "C1"


def test_humaneva_skew_follows_bouguet(tmp_path):
    values = list(HUMANEVA_C1)
    values[4] = 0.01  # alpha_c
    cam = read_humaneva_cal(write_cal(tmp_path / "C1.cal", values), name="cam", size=(644, 484))
    assert cam.name == "cam" and cam.size == (644, 484)
    assert cam.K[0, 1] == pytest.approx(0.01 * 765.789418)
    X = np.array([0.3, -0.2, 1.1])  # metres
    xc = cam.R @ X + cam.t
    x, y = xc[:2] / xc[2]
    k1, k2, p1, p2, k3 = values[5:10]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    expected = [values[0] * (xd + 0.01 * yd) + values[2], values[1] * yd + values[3]]
    np.testing.assert_allclose(cam.project(X), expected, atol=1e-9)


def test_humaneva_errors(tmp_path):
    with pytest.raises(CalibrationError, match=r"short.cal: .*22 numbers.*got 21"):
        read_humaneva_cal(write_cal(tmp_path / "short.cal", HUMANEVA_C1[:-1]))
    path = tmp_path / "text.cal"
    path.write_text("765.7 abc")
    with pytest.raises(CalibrationError, match=r"text\.cal: HumanEva \.cal must hold only numbers"):
        read_humaneva_cal(path)
    values = list(HUMANEVA_C1)
    values[10:19] = [1, 0, 0, 0, 1, 0, 0, 0, 2]
    with pytest.raises(CalibrationError, match="rotation is not a rotation matrix"):
        read_humaneva_cal(write_cal(tmp_path / "rot.cal", values))


# -------------------------------------------------------------------------------- Qualisys
def test_qualisys_matches_charuco_calibration(shared_data):
    root = shared_data / POSE2SIM
    qca = read_calibration(root / QCA)
    charuco = read_calibration(root / CHARUCO)
    assert [c.name for c in qca] == ["cam01", "cam02", "cam03", "cam04"]
    assert all(c.size == (1088, 1920) for c in qca)
    np.testing.assert_allclose(qca[0].K[0, 0], 107599.671875 / 64)
    np.testing.assert_allclose(qca[0].dist, [-0.046183, 0.139983, 0.000608, 0.00069, 0.0])
    # measured: centres 5-14 cm apart (independent calibrations)
    for a, b in zip(qca, charuco, strict=True):
        assert np.linalg.norm(a.centre - b.centre) < 0.2
    _, _, points, meta = read_trc(root / TRC)
    assert meta["Units"] == "m"
    joints = points[50][:, [2, 0, 1]]  # world (x, y, z) = (trc Z, trc X, trc Y)
    for a, b in zip(qca, charuco, strict=True):
        pa, depth_a = a.project(joints, return_depth=True)
        pb, depth_b = b.project(joints, return_depth=True)
        assert (depth_a > 0).all() and (depth_b > 0).all()
        assert a.in_image(pa).all() and b.in_image(pb).all()
        # measured: at most 34 px apart (cam03), 9-29 px on average
        assert np.linalg.norm(pa - pb, axis=-1).max() < 60


def test_qualisys_errors(tmp_path):
    path = tmp_path / "bad.qca.txt"
    path.write_text("<calibration><cameras>")
    with pytest.raises(CalibrationError, match=r"bad\.qca\.txt: not a valid Qualisys XML"):
        read_qualisys_qca(path)
    path.write_text('<calibration><cameras><camera serial="c1"><fov_video left="0"/>'
                    "</camera></cameras></calibration>")
    with pytest.raises(CalibrationError, match=r"camera 0 \(c1\).*lacks attribute 'top'"):
        read_calibration(path)


def test_read_calibration_rejects_unknown_suffix(tmp_path):
    path = tmp_path / "cameras.json"
    path.write_text("{}")
    with pytest.raises(CalibrationError, match=r"cameras\.json: unknown calibration format"):
        read_calibration(path)


# ------------------------------------------------------------------------------------- TRC
def test_trc_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    names = ["RHip", "LHip", "Head"]
    times = np.arange(5) / 60.0
    points = rng.normal(size=(5, 3, 3))
    points[2, 1] = np.nan  # a missing marker
    path = tmp_path / "out.trc"
    write_trc(path, names, times, points, units="mm")
    names2, times2, points2, meta = read_trc(path)
    assert names2 == names
    np.testing.assert_array_equal(times2, times)
    np.testing.assert_array_equal(points2, points)  # NaN where NaN
    assert meta["Units"] == "mm" and meta["NumFrames"] == 5 and meta["NumMarkers"] == 3
    assert meta["DataRate"] == pytest.approx(60.0)


def test_trc_real_file_and_errors(shared_data, tmp_path):
    names, times, points, meta = read_trc(shared_data / POSE2SIM / TRC)
    assert len(names) == 21 and names[:2] == ["RHip", "RKnee"]
    assert points.shape == (100, 21, 3) and meta["DataRate"] == 60
    np.testing.assert_allclose(times[:2], [1 / 60, 2 / 60])
    np.testing.assert_allclose(points[0, 0], [-0.06497214796810755, 0.9015045550714222,
                                              -1.4005886926185436])
    path = tmp_path / "bad.trc"
    lines = (shared_data / POSE2SIM / TRC).read_text().splitlines()[:7]
    lines[6] = lines[6].replace("\t", "\tx", 1)
    path.write_text("\n".join(lines))
    with pytest.raises(TRCError, match=r"bad.trc, line 7: 'x.*' is not a number"):
        read_trc(path)
    with pytest.raises(ValueError, match=r"points must have shape \(T=2, M=1, 3\)"):
        write_trc(path, ["a"], [0.0, 1.0], np.zeros((2, 2, 3)))
