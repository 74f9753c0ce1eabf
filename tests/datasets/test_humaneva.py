"""HumanEva-I reader and conversion, on a tree written here in the format of FORMAT.md.

The fixture inverts the official construction (FORMAT.md section 12): from known joints of a
simple moving skeleton it places the Plug-in-Gait virtual points so that the official 20 end
points give back exactly those joints, and writes .cal, .ofs, .mat (scipy), .mp and MJPG videos.
"""

import cv2
import numpy as np
import pytest
import scipy.io
from scipy.optimize import minimize

from eetrack.datasets.humaneva.convert import convert
from eetrack.datasets.humaneva.joints import (
    ENDPOINT_NAMES,
    endpoints_from_joints,
    joints_from_endpoints,
    official_error_mm,
    official_terms_mm,
    torso_offset,
)
from eetrack.datasets.humaneva.layout import HumanEvaError, locate, partition_frames, read_camera
from eetrack.datasets.humaneva.measurements import read_measurements
from eetrack.datasets.humaneva.mocap import Mocap, read_mocap
from eetrack.datasets.humaneva.pose import PHYSICAL_MARKERS, SEGMENTS
from eetrack.datasets.humaneva.sync import SyncOffsets, read_ofs, synchronise
from eetrack.datasets.humaneva.trial import HumanEvaTrial
from eetrack.geometry.body import JOINT_NAMES
from eetrack.io.sequence import SequenceFolder
from eetrack.reporting.evaluation import joint_errors_mm

J = {n: i for i, n in enumerate(JOINT_NAMES)}
# S1 C1 (FORMAT.md section 9); C2, C3: VideoPose3D's extrinsics with C1's intrinsics
INTRINSICS = [765.789418, 765.330306, 299.773675, 232.347455, 0.0,
              -0.289415, 0.105962, -0.001358, 0.001130, 0.0]
EXTRINSICS = {
    "C1": ([-0.143362, 0.989627, 0.009217, 0.167173, 0.033395, -0.985362,
            -0.975449, -0.139723, -0.170226], [-88.085494, 804.781346, 4315.339452]),
    "C2": ([0.96536, 0.260047, -0.02135, 0.015062, -0.137226, -0.990425,
            -0.260487, 0.955795, -0.136389], [206.116323, 955.685223, 4062.328356]),
    "C3": ([-0.981626, -0.190691, -0.006908, -0.014161, 0.108902, -0.993952,
            0.19029, -0.975591, -0.109601], [-26.307162, 987.199061, 4129.643197]),
}
MEASUREMENTS = {"Bodymass": 70.0, "Height": 1780.0, "InterAsisDistance": 250.0,
                "LKneeWidth": 104.0, "RKneeWidth": 102.0, "LAnkleWidth": 72.0,
                "RAnkleWidth": 70.0, "LShoulderOffset": 46.0, "RShoulderOffset": 44.0,
                "LElbowWidth": 74.0, "RElbowWidth": 72.0, "LWristWidth": 54.0,
                "RWristWidth": 52.0, "HeadOffset": 0.0}
SHOULDER_MARKERS_MM = 380.0  # |LSHO - RSHO|, so r = 380 / 2 - 7 = 183 mm
R_M = (SHOULDER_MARKERS_MM / 2 - 7) / 1000
N_GT = 24  # ground-truth frames j = 0..23 at 60 Hz
PREROLL = 10  # mocap rows before GT frame 0
DELAYS = {"C1": 2, "C2": 1, "C3": 3}  # leading video frames per camera
IM_ST = 3
MISSING_MARKER_FRAME, MISSING_VIRTUAL_FRAME = 9, 12  # GT frames made invalid


# ---------------------------------------------------------------------------- known motion
def known_joints(time_s):
    """(N, 15, 3) joints in mm of a skeleton walking along +x, at times (N,)."""
    t = np.asarray(time_s, float)
    ph = 2 * np.pi * 1.1 * t
    out = np.zeros((t.size, 15, 3))
    pelvis = np.stack([-300 + 1200 * t, 40 * np.sin(ph / 2), 950 + 15 * np.cos(2 * ph)], -1)
    lean = np.stack([0.08 + 0.02 * np.sin(ph), 0.03 * np.sin(ph / 2), np.ones_like(t)], -1)
    lean /= np.linalg.norm(lean, axis=-1, keepdims=True)
    thorax = pelvis + 500 * lean
    tilt = np.stack([0.05 + 0.03 * np.cos(ph), 0.02 * np.sin(ph), np.ones_like(t)], -1)
    head = thorax + 300 * tilt / np.linalg.norm(tilt, axis=-1, keepdims=True)
    out[:, J["pelvis"]], out[:, J["thorax"]], out[:, J["head"]] = pelvis, thorax, head
    for side, lat in (("l", 1.0), ("r", -1.0)):
        swing = lat * 0.4 * np.sin(ph)

        def limb(start, length, angle, spread, _t=t):
            d = np.stack([np.sin(angle), np.full_like(_t, spread), -np.cos(angle)], -1)
            return start + length * d / np.linalg.norm(d, axis=-1, keepdims=True)

        shoulder = thorax + np.stack([0 * t, lat * 180 + 0 * t, -20 + 0 * t], -1)
        elbow = limb(shoulder, 290, -swing, lat * 0.1)
        wrist = limb(elbow, 260, -swing + 0.4 + 0.2 * np.sin(ph), lat * 0.05)
        hip = pelvis + np.stack([0 * t, lat * 100 + 0 * t, 0 * t], -1)
        knee = limb(hip, 430, swing, lat * 0.03)
        ankle = limb(knee, 420, swing - 0.3 * (1 + np.sin(ph + lat)), 0.0)
        for name, value in (("shoulder", shoulder), ("elbow", elbow), ("wrist", wrist),
                            ("hip", hip), ("knee", knee), ("ankle", ankle)):
            out[:, J[f"{side}_{name}"]] = value
    return out


# ------------------------------------------------------------- markers from joints (FORMAT 12)
FORWARD = np.array([1.0, 0.0, 0.0])


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def perp(ref, v):
    """Unit vector of ``ref`` orthogonal to unit ``v``, (N, 3)."""
    ref = np.broadcast_to(ref, v.shape)
    return unit(ref - np.sum(ref * v, -1, keepdims=True) * v)


def segment(origin, z, x, p_dist=100.0):
    """Columns O, P (+z), A (+x), L (+y) of a segment; z, x orthonormal (N, 3)."""
    y = np.cross(z, x)
    return [origin, origin + np.reshape(p_dist, (-1, 1)) * z, origin + 100 * x, origin + 100 * y]


def torso_residuals_mm(w, P, Th, Hd, r):
    """(N, 2) residuals of FORMAT.md section 12's two torso equations for TRXO = Th + w (mm)."""
    v = Th - P
    u, L1 = unit(v - w), np.linalg.norm(v - w, axis=-1)
    theta = np.arctan2(r / 2, L1)[:, None]
    pelo = P + 50 * (-np.sin(theta) * u + np.cos(theta) * perp(FORWARD, u))
    return np.stack([np.linalg.norm(Th + w - pelo, axis=-1) - L1,
                     np.linalg.norm(Hd - Th - w, axis=-1) - 316.103], axis=-1)


def markers_from_joints(joints, r=SHOULDER_MARKERS_MM / 2 - 7):
    """Labels and (N, P, 3) markers (mm) whose official end points give ``joints``."""
    P, Th, Hd = joints[:, J["pelvis"]], joints[:, J["thorax"]], joints[:, J["head"]]
    w, solved = torso_offset(P / 1000, Th / 1000, Hd / 1000, r / 1000, FORWARD)
    assert solved.all()
    w = 1000 * w
    v = Th - P
    u, L1 = unit(v - w), np.linalg.norm(v - w, axis=-1)
    theta = np.arctan2(r / 2, L1)[:, None]
    f = perp(FORWARD, u)
    xp, zp = -np.sin(theta) * u + np.cos(theta) * f, np.cos(theta) * u + np.sin(theta) * f
    trxo = Th + w
    up = unit(v)
    cols = {"PELO": segment(P + 50 * xp, zp, xp),
            "TRXO": segment(trxo, up, perp(FORWARD, up)),
            "HEDO": segment(Hd, unit(Hd - trxo), perp(FORWARD, unit(Hd - trxo)))}
    for s, side in (("L", "l"), ("R", "r")):
        hip, knee, ankle = (joints[:, J[f"{side}_{n}"]] for n in ("hip", "knee", "ankle"))
        zf, zt = unit(hip - knee), unit(knee - ankle)
        cols[f"{s}FEO"] = segment(knee, zf, perp(FORWARD, zf), np.linalg.norm(hip - knee, axis=-1))
        cols[f"{s}TIO"] = segment(ankle, zt, perp(FORWARD, zt),
                                  np.linalg.norm(knee - ankle, axis=-1))
        sh, el, wr = (joints[:, J[f"{side}_{n}"]] for n in ("shoulder", "elbow", "wrist"))
        off = MEASUREMENTS[f"{s}ShoulderOffset"]
        ww, Lu = unit(sh - el), np.linalg.norm(sh - el, axis=-1, keepdims=True)
        phi = np.arctan2(off / 2, Lu)
        g = perp(FORWARD, ww)
        zh, xh = np.cos(phi) * ww - np.sin(phi) * g, np.sin(phi) * ww + np.cos(phi) * g
        huo = sh - Lu * zh
        m, Ll = unit(wr - el), np.linalg.norm(wr - el, axis=-1, keepdims=True)
        h = perp(FORWARD, m)
        zr, xr = -np.cos(phi) * m + np.sin(phi) * h, np.sin(phi) * m + np.cos(phi) * h
        cols[f"{s}CLO"] = segment(sh, up, perp(FORWARD, up))
        cols[f"{s}HUO"] = segment(huo, zh, xh)
        cols[f"{s}RAO"] = segment(huo - Ll * zr, zr, xr)
    mid = (joints[:, J["l_shoulder"]] + joints[:, J["r_shoulder"]]) / 2
    lat = unit(joints[:, J["l_shoulder"]] - joints[:, J["r_shoulder"]])
    physical = {"LSHO": mid + SHOULDER_MARKERS_MM / 2 * lat + [0, 0, 40],
                "RSHO": mid - SHOULDER_MARKERS_MM / 2 * lat + [0, 0, 40],
                "STRN": Th + np.array([90, 0, -150]), "T10": Th + np.array([-100, 0, -200]),
                "LBHD": Hd + np.array([-80, 60, -60]), "RFHD": Hd + np.array([80, -60, -60])}
    labels, columns = [], []
    for i, name in enumerate(PHYSICAL_MARKERS):
        spellings = name.split("|")
        name = spellings[i % len(spellings)]  # LFRM and RFRA
        labels.append(name)
        columns.append(physical.get(name, joints[:, i % 15] + [7.0 + i, 3.0, 5.0]))
    for seg in SEGMENTS:
        labels += [seg[:3] + c for c in "OPAL"]
        columns += cols[seg]
    labels.append("LKneeAngles")  # a Plug-in-Gait output that is never used
    columns.append(np.full_like(P, 12.0))
    return labels, np.stack(columns, axis=1)


# --------------------------------------------------------------------------------- writers
def cell(*strings):
    out = np.empty((1, len(strings)), dtype=object)
    for i, s in enumerate(strings):
        out[0, i] = s
    return out


def parameter_group(labels, n_rows):
    par_t = [(n, object) for n in ("name", "datatype", "dim", "data", "description")]
    grp_t = [(n, object) for n in ("name", "description", "Parameter")]
    entries = [("USED", 2, [], np.array([[float(len(labels))]])),
               ("SCALE", 4, [], np.array([[-1.0]])), ("RATE", 4, [], np.array([[120.0]])),
               ("FRAMES", 2, [], np.array([[float(n_rows)]])),
               ("LABELS", -1, [12, len(labels)], cell(*labels)), ("UNITS", -1, [2], cell("mm"))]
    params = np.empty((1, len(entries)), dtype=par_t)
    for i, (name, dtype, dim, data) in enumerate(entries):
        params[0, i] = (cell(name), float(dtype), np.array([dim], float), data, cell(""))
    groups = np.empty((1, 3), dtype=grp_t)
    empty = np.zeros((0, 0))
    groups[0, 0] = (empty, empty, empty)  # a gap in the group ids
    groups[0, 1] = (cell("POINT"), cell("3-D point parameters"), params)
    analog = np.empty((1, 1), dtype=par_t)
    analog[0, 0] = (cell("RATE"), 4.0, empty, np.array([[1080.0]]), empty)
    groups[0, 2] = (cell("ANALOG"), cell("analog data"), analog)
    return groups


def write_mat(path, labels, markers, **replace):
    F, P = markers.shape[:2]
    variables = dict(Markers=markers, VideoFrameRate=np.array([[120.0]]),
                     AnalogSignals=np.zeros((0, 0)), AnalogFrameRate=np.array([[1080.0]]),
                     Event=np.zeros((0, 0)), ParameterGroup=parameter_group(labels, F),
                     CameraInfo=np.zeros((F, P)), ResidualError=np.zeros((F, P)))
    variables.update(replace)
    scipy.io.savemat(path, {k: v for k, v in variables.items() if v is not None}, format="5")


def write_numbers(path, values):
    path.write_text("".join(f"{v:f} \n" for v in values))


def video_level(index):
    return 20 + 8 * index


def write_video(path, n_frames):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 60.0, (640, 480))
    for v in range(n_frames):
        shown = 0 if 1 <= v <= 4 else v  # raw frames 2..5 repeat frame 1 (XVID start bug)
        writer.write(np.full((480, 640, 3), video_level(shown), np.uint8))
    writer.release()


def mocap_time_s(rows):
    """Time of 1-based mocap rows; GT frame j is at row PREROLL + 1 + 2j."""
    return (np.asarray(rows, float) - PREROLL - 1) / 120.0


def write_walking_trial(root, missing: dict[int, str]):
    """S1 Walking trial 1 under ``root``: calibration, sync, videos, mocap, static trial, .mp.

    ``missing`` maps ground-truth frames to a marker zeroed (made invalid) in that frame.
    Returns the subject folder.
    """
    base = root / "S1"
    for sub in ("Calibration_Data", "Image_Data", "Sync_Data", "Mocap_Data"):
        (base / sub).mkdir(parents=True)
    for cam, (R, T) in EXTRINSICS.items():
        write_numbers(base / "Calibration_Data" / f"{cam}.cal", INTRINSICS + R + T)
        write_numbers(base / "Sync_Data" / f"Walking_1_({cam}).ofs",
                      [IM_ST + DELAYS[cam], PREROLL + 1 + 2 * (IM_ST - 1), 2.0])
        write_video(base / "Image_Data" / f"Walking_1_({cam}).avi", DELAYS[cam] + N_GT)
    rows = np.arange(1, PREROLL + 2 * N_GT + 4)
    labels, markers = markers_from_joints(known_joints(mocap_time_s(rows)))
    for frame, marker in missing.items():
        markers[PREROLL + 2 * frame, labels.index(marker)] = 0.0  # 0-based row of that GT frame
    write_mat(base / "Mocap_Data" / "Walking_1.mat", labels, markers)
    write_mat(base / "Mocap_Data" / "Static.mat", labels, markers[:8])
    (base / "Mocap_Data" / "S1.mp").write_text(
        "".join(f"${k} = {v}\n" for k, v in MEASUREMENTS.items()))
    return base


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    root = tmp_path_factory.mktemp("humaneva")
    write_walking_trial(root, {MISSING_MARKER_FRAME: "LTOE", MISSING_VIRTUAL_FRAME: "RTIA"})
    return root


# ------------------------------------------------------------------------------------ tests
def test_calibration_projects_like_bouguet(tree):
    cam = read_camera(tree / "S1" / "Calibration_Data" / "C1.cal")
    np.testing.assert_allclose(cam.t, np.array(EXTRINSICS["C1"][1]) / 1000, atol=1e-12)
    np.testing.assert_allclose(cam.centre, [4.0622, 0.6632, 1.5284], atol=1e-4)
    X = np.array([120.0, -250.0, 1100.0])  # mm
    Xc = np.reshape(EXTRINSICS["C1"][0], (3, 3)) @ X + EXTRINSICS["C1"][1]
    x, y = Xc[0] / Xc[2], Xc[1] / Xc[2]
    k1, k2, p1, p2, k3 = INTRINSICS[5:]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    fx, fy, cx, cy, alpha = INTRINSICS[:5]
    expected = [fx * (xd + alpha * yd) + cx, fy * yd + cy]
    np.testing.assert_allclose(cam.project(X / 1000), expected, atol=1e-4)


def test_official_synchronisation_by_hand():
    offsets = {"C3": SyncOffsets(9, 28, 1.98), "C1": SyncOffsets(10, 30, 2.0),
               "C2": SyncOffsets(12, 33, 2.02)}
    # T0 = 30, starts 10, 12 - 3/2.02, 9 + 2/1.98; S = 2; min start 10 -> T0 = 30 - 2 * 9
    sync = synchronise(offsets)
    assert sync.mocap_start == pytest.approx(12.0)
    assert sync.mocap_per_frame == pytest.approx(2.0)
    assert sync.video_start == {"C1": 1, "C2": 2, "C3": 1}
    assert sync.mocap_time([6])[0] == pytest.approx(22.0)
    assert sync.video_index("C2", [6])[0] == 6  # 1-based frame 2 + 6 - 1 = 7
    # T0 would be 3 - 2 * 38 < 1: the starts move on by 37 frames and T0 = 1
    sync = synchronise({"C1": SyncOffsets(50, 3, 2.0), "C2": SyncOffsets(40, 5, 2.0)})
    assert (sync.mocap_start, sync.video_start) == (1.0, {"C1": 49, "C2": 38})
    assert SyncOffsets(40, 5, 2.0).mocap_row(38) == 1.0


def test_fixture_sync_files_map_frames_as_documented(tree):
    trial = HumanEvaTrial.open(tree, "S1", "Walking", 1)
    assert read_ofs(trial.files.sync["C2"]) == SyncOffsets(IM_ST + 1, PREROLL + 5, 2.0)
    d0 = min(DELAYS.values())
    assert trial.sync.mocap_start == PREROLL + 1 - 2 * d0
    assert trial.sync.video_start == {c: d - d0 + 1 for c, d in DELAYS.items()}
    # synced frame k is GT frame j = k - 1 - d0, at video index DELAYS[c] + j
    assert trial.last_frame() == min(N_GT + d - (d - d0 + 1) for d in DELAYS.values())
    ks = np.array([6, 7, 15])
    for views, k in zip(trial.images(ks), ks, strict=True):
        for cam, image in zip(trial.files.cameras, views, strict=True):
            level = video_level(DELAYS[cam] + k - 1 - d0)
            assert abs(float(image.mean()) - level) < 3


def test_reader_recovers_known_joints(tree):
    trial = HumanEvaTrial.open(tree, "S1", "Walking", 1)
    assert trial.torso_radius == pytest.approx((SHOULDER_MARKERS_MM / 2 - 7) / 1000)
    ks = np.arange(6, trial.last_frame() + 1)
    endpoints, joints, valid = trial.groundtruth(ks)
    j = ks - 1 - min(DELAYS.values())
    truth = known_joints(j / 60.0) / 1000
    bad = np.isin(j, [MISSING_MARKER_FRAME, MISSING_VIRTUAL_FRAME])
    np.testing.assert_array_equal(valid, ~bad)
    assert np.isnan(joints[j == MISSING_VIRTUAL_FRAME]).all()
    assert np.abs(joints[valid] - truth[valid]).max() < 1e-6
    assert np.abs(joints[j == MISSING_MARKER_FRAME] - truth[j == MISSING_MARKER_FRAME]).max() < 1e-6
    # the fixture puts the elbow origin where the tilted upper arm ends (FORMAT.md section 12)
    upper, lower = (ENDPOINT_NAMES.index(n) for n in ("upperLArmDistal", "lowerLArmProximal"))
    np.testing.assert_allclose(endpoints[valid, upper], endpoints[valid, lower], atol=1e-9)


def test_fractional_rows_interpolate_the_mocap(tree):
    mocap = read_mocap(tree / "S1" / "Mocap_Data" / "Walking_1.mat")
    trial = HumanEvaTrial.open(tree, "S1", "Walking", 1, cameras=())
    row = PREROLL + 1 + 2 * 4  # 1-based
    markers = np.repeat(mocap.markers[row - 1:row], 2, axis=0)
    step = np.array([0.04, -0.02, 0.01])
    markers[1] += step
    trial.mocap = Mocap(markers, mocap.labels, mocap.path)
    endpoints, valid = trial.pose_at(np.array([1.0, 1.25, 2.0]))
    assert valid.all()
    truth = known_joints([4 / 60.0])[0] / 1000
    for a, joints in zip((0.0, 0.25, 1.0), joints_from_endpoints(endpoints), strict=True):
        np.testing.assert_allclose(joints, truth + a * step, atol=1e-6)


def test_official_error_by_hand():
    truth = np.random.default_rng(0).normal(size=(1, 20, 3))
    offset = np.zeros((1, 20, 3))
    for name, d in (("torsoDistal", [10, 0, 0]), ("upperLArmDistal", [6, 0, 0]),
                    ("headDistal", [30, 0, 0]), ("lowerRLegDistal", [3, 4, 0])):
        offset[0, ENDPOINT_NAMES.index(name)] = d
    estimate = truth + offset / 1000
    # 10 one-point terms (pelvis 10, head 30, R ankle 5) and the L elbow (6 + 0) / 2; the thorax,
    # R elbow and knees have two zero distances and are dropped: 48 / 11
    assert official_error_mm(estimate, truth)[0] == pytest.approx(48 / 11)
    # relative to torsoDistal: every point is 10 mm off except upperLArmDistal 4, headDistal 20,
    # lowerRLegDistal sqrt(65); thorax (10 + 20) / 2, L elbow (4 + 10) / 2, head term 10
    expected = (15 + 7 + np.sqrt(65) + 11 * 10) / 14
    assert official_error_mm(estimate, truth, relative=True)[0] == pytest.approx(expected)
    joints = joints_from_endpoints(truth)
    np.testing.assert_allclose(joints_from_endpoints(endpoints_from_joints(joints, R_M)), joints)


def _smallest_solution_mm(P, Th, Hd, r):
    """scipy's SLSQP: the smallest w solving the torso equations for one pose (3,) mm."""
    def residuals(w):
        return torso_residuals_mm(w[None], P[None], Th[None], Hd[None], r)[0]

    return minimize(lambda w: w @ w, np.zeros(3), method="SLSQP",
                    options={"ftol": 1e-16, "maxiter": 1000},
                    constraints=[{"type": "eq", "fun": residuals}]).x


def test_torso_offset_is_the_smallest_solution_of_the_torso_equations():
    joints = known_joints(np.linspace(0, 2, 300))
    P, Th, Hd = joints[:, J["pelvis"]], joints[:, J["thorax"]], joints[:, J["head"]]
    r = SHOULDER_MARKERS_MM / 2 - 7
    # the walk, and head tops tilted from 23 degrees back to 23 forward at 200 mm, which passes
    # the torso's normal (where the circle of solutions is nearly equidistant from the origin)
    tilt = np.linspace(-0.4, 0.4, 81)
    scan = Th[0] + 200 * np.stack([np.sin(tilt), 0.01 * np.cos(7 * tilt), np.cos(tilt)], -1)
    cases = [(P, Th, Hd), (np.broadcast_to(P[0], scan.shape), np.broadcast_to(Th[0], scan.shape),
                           scan)]
    for pelvis, thorax, head in cases:
        w, solved = torso_offset(pelvis / 1000, thorax / 1000, head / 1000, r / 1000, FORWARD)
        assert solved.all()
        w = 1000 * w
        assert np.abs(torso_residuals_mm(w, pelvis, thorax, head, r)).max() < 1e-6
        for n in range(0, len(w), 10):
            other = _smallest_solution_mm(pelvis[n], thorax[n], head[n], r)
            assert np.abs(torso_residuals_mm(other[None], pelvis[n:n + 1], thorax[n:n + 1],
                                             head[n:n + 1], r)).max() < 1e-5
            assert np.linalg.norm(w[n]) <= np.linalg.norm(other) + 1e-4
    # a head top 320 mm from the thorax: no solution; the thorax is kept exact
    far = joints.copy()
    far[:, J["head"]] = Th + 320 * unit(Hd - Th)
    w, solved = torso_offset(P / 1000, Th / 1000, far[:, J["head"]] / 1000, r / 1000, FORWARD)
    assert not solved.any() and not w.any()
    endpoints = endpoints_from_joints(far / 1000, r / 1000)
    for name in ("torsoProximal", "headProximal"):
        np.testing.assert_array_equal(endpoints[:, ENDPOINT_NAMES.index(name)], Th / 1000)


#: the terms with two end points, and their end points (FORMAT.md section 7)
PAIRED = {"thorax": ("torsoProximal", "headProximal"),
          "l_elbow": ("upperLArmDistal", "lowerLArmProximal"),
          "r_elbow": ("upperRArmDistal", "lowerRArmProximal"),
          "l_knee": ("upperLLegDistal", "lowerLLegProximal"),
          "r_knee": ("upperRLegDistal", "lowerRLegProximal")}


def fixture_truth(tree):
    """The fixture's valid ground truth: end points (T, 20, 3), joints (T, 15, 3) m, and r."""
    trial = HumanEvaTrial.open(tree, "S1", "Walking", 1, cameras=())
    endpoints, joints, valid = trial.groundtruth(np.arange(6, trial.last_frame() + 1))
    return endpoints[valid], joints[valid], trial.torso_radius


def separation_mm(endpoints, a, b):
    """(T,) distance between two named end points, mm."""
    return 1000 * np.linalg.norm(endpoints[:, ENDPOINT_NAMES.index(a)]
                                 - endpoints[:, ENDPOINT_NAMES.index(b)], axis=-1)


def test_official_error_of_the_ground_truth_against_itself_is_zero(tree):
    truth, joints, r = fixture_truth(tree)
    np.testing.assert_array_equal(official_error_mm(truth, truth), 0.0)
    np.testing.assert_array_equal(official_error_mm(truth, truth, relative=True), 0.0)
    terms = official_terms_mm(truth, truth)
    paired = [J[n] for n in PAIRED]
    assert np.isnan(terms[:, paired]).all()  # both distances exactly 0: dropped, as officially
    np.testing.assert_array_equal(np.delete(terms, paired, axis=1), 0.0)
    # the ground truth's 15 joints, turned into end points, are its end points again
    assert (separation_mm(truth, *PAIRED["thorax"]) > 100).all()  # the fixture's 2|w|
    np.testing.assert_allclose(endpoints_from_joints(joints, r), truth, rtol=0, atol=1e-9)
    assert np.nanmax(official_terms_mm(endpoints_from_joints(joints, r), truth)) < 1e-6


def test_ground_truth_moved_by_an_offset_gives_that_offset_on_every_term(tree):
    truth, joints, r = fixture_truth(tree)
    offset = np.array([0.030, -0.040, 0.012])  # metres; |offset| = 52 mm
    norm_mm = 1000 * np.linalg.norm(offset)
    np.testing.assert_allclose(official_terms_mm(truth + offset, truth), norm_mm, atol=1e-9)
    np.testing.assert_allclose(official_error_mm(truth + offset, truth), norm_mm, atol=1e-9)
    assert official_error_mm(truth + offset, truth, relative=True).max() < 1e-9
    np.testing.assert_allclose(joint_errors_mm(joints + offset, joints), norm_mm, atol=1e-9)
    # the same offset on the 15 joints: their end points move with them
    moved = official_terms_mm(endpoints_from_joints(joints + offset, r), truth)
    np.testing.assert_allclose(moved, norm_mm, atol=1e-6)


def test_official_terms_and_joint_errors_agree_where_they_name_the_same_point(tree):
    truth, joints, r = fixture_truth(tree)
    estimate = joints + np.random.default_rng(4).normal(scale=0.02, size=joints.shape)
    official = official_terms_mm(endpoints_from_joints(estimate, r), truth)
    per_joint = joint_errors_mm(estimate, joints)
    # one end point, or two that are one point of the fixture (FORMAT.md section 12): the
    # official term is the distance to the joint
    for name in ("l_elbow", "r_elbow", "l_knee", "r_knee"):
        assert separation_mm(truth, *PAIRED[name]).max() < 1e-6
    same = [J[n] for n in JOINT_NAMES if n != "thorax"]
    np.testing.assert_allclose(official[:, same], per_joint[:, same], atol=1e-6)
    # the thorax term averages the distances to torsoProximal = Th - w and headProximal = Th + w:
    # at least the thorax joint's error, at most that plus |w_estimate - w_truth|
    tp, hp = (ENDPOINT_NAMES.index(n) for n in PAIRED["thorax"])
    estimate_w = (endpoints_from_joints(estimate, r)[:, hp] - estimate[:, J["thorax"]])
    change = 1000 * np.linalg.norm(estimate_w - (truth[:, hp] - truth[:, tp]) / 2, axis=-1)
    thorax, own = official[:, J["thorax"]], per_joint[:, J["thorax"]]
    assert (thorax >= own - 1e-9).all() and (thorax <= own + change + 1e-9).all()
    assert change.max() > 1  # the estimate's own w: this noise turns it
    # a pose moved and turned about the vertical: its end points are the ground truth's, moved
    # and turned alike (the mapping follows the pose's own forward direction); the thorax term
    # then measures how far the turn carries torsoProximal and TRXO, not the thorax joint
    c, s = np.cos(0.2), np.sin(0.2)
    turn = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    pelvis = joints[:, J["pelvis"]][:, None]
    shift = np.array([0.01, 0.02, -0.01])
    rigid = (joints - pelvis) @ turn.T + pelvis + shift
    np.testing.assert_allclose(endpoints_from_joints(rigid, r),
                               (truth - pelvis) @ turn.T + pelvis + shift, atol=1e-9)


def test_partitions_and_measurements(tree):
    assert partition_frames("S1", "Walking", 1, "validate") == (6, 590)
    assert partition_frames("S1", "Walking", 1, "train") == (591, 1203)
    assert partition_frames("S3", "Box", 2, "test") == (6, 753)
    assert partition_frames("S2", "Jog", 3, "train") == (1, 1573)
    assert partition_frames("S4", "Combo", 2, "test") == (6, 1102)
    with pytest.raises(HumanEvaError, match="no 'validate' partition"):
        partition_frames("S4", "Walking", 1, "validate")
    with pytest.raises(HumanEvaError, match="trial 2 has no 'train'"):
        partition_frames("S1", "Walking", 2, "train")
    trial = HumanEvaTrial.open(tree, "S1", "Walking", 1)
    assert trial.measurements["LShoulderOffset"] == 46.0
    radii = trial.body_radii()
    assert radii["l_shin"] == pytest.approx((0.052, 0.036))
    assert radii["r_forearm"] == pytest.approx((0.036, 0.026))
    assert radii["l_upperarm"] == pytest.approx((0.046, 0.037))
    assert radii["l_thigh"][0] == pytest.approx((0.183 + 0.007) / 2)


def test_errors(tree, tmp_path):
    for args, message in ((("S9", "Walking", 1), "unknown HumanEva subject 'S9'"),
                          (("S1", "Run", 1), "unknown HumanEva action 'Run'"),
                          (("S1", "Walking", 4), "unknown HumanEva trial 4"),
                          (("S2", "Walking", 1), r"S2: no such subject folder \(found \['S1'\]\)"),
                          (("S1", "Jog", 1), r"Jog_1_\(C1\).ofs: missing sync file")):
        with pytest.raises(HumanEvaError, match=message):
            locate(tree, *args)
    with pytest.raises(HumanEvaError, match="unknown HumanEva camera 'C4'"):
        locate(tree, "S1", "Walking", 1, ["C1", "C4"])
    mocap = read_mocap(tree / "S1" / "Mocap_Data" / "Walking_1.mat")
    labels, markers = list(mocap.labels), mocap.markers * 1000
    cases = {"flat": (labels, markers, {"Markers": markers[:, :, 0]},
                      r"flat.mat: Markers must have shape \(frames, points, 3\)"),
             "nogroup": (labels, markers, {"ParameterGroup": None},
                         r"missing variable\(s\) \['ParameterGroup'\]"),
             "short": (labels[:-1], markers, {},
                       f"has {len(labels) - 1} labels but Markers has {len(labels)} points")}
    for name, (lab, mark, replace, message) in cases.items():
        write_mat(tmp_path / f"{name}.mat", lab, mark, **replace)
        with pytest.raises(HumanEvaError, match=message):
            read_mocap(tmp_path / f"{name}.mat")
    renamed = [lab.replace("RHUO", "RHUX") for lab in labels]
    write_mat(tmp_path / "nohumerus.mat", renamed, markers)
    trial = HumanEvaTrial.open(tree, "S1", "Walking", 1, cameras=())
    trial.mocap = read_mocap(tmp_path / "nohumerus.mat")
    with pytest.raises(HumanEvaError, match=r"nohumerus\.mat: no point labelled 'RHUO'"):
        trial.pose_at(np.array([12.0]))
    with pytest.raises(HumanEvaError, match=r"within 1\.\.61"):
        HumanEvaTrial.open(tree, "S1", "Walking", 1, cameras=()).pose_at(np.array([61.5]))
    (tmp_path / "S1.mp").write_text("$LKneeWidth = 100\n$Height = 1700\n")
    with pytest.raises(HumanEvaError, match=r"S1.mp: missing parameter\(s\) \['RKneeWidth'"):
        read_measurements(tmp_path / "S1.mp")
    write_numbers(tmp_path / "C9.cal", INTRINSICS)
    with pytest.raises(HumanEvaError, match=r"C9\.cal: HumanEva \.cal must hold 22 numbers"):
        read_camera(tmp_path / "C9.cal")


def test_convert_writes_a_sequence(tree, tmp_path):
    out = convert(tree, "S1", "Walking", 1, ["C1", "C2", "C3"], frames="6:15",
                  out=tmp_path / "seq")
    d0 = min(DELAYS.values())
    j = np.arange(6, 16) - 1 - d0
    with SequenceFolder.open(out) as seq:
        assert seq.n_frames == 10 and seq.fps == 60.0 and seq.camera_names == ["C1", "C2", "C3"]
        gt = seq.groundtruth
        np.testing.assert_array_equal(gt.valid, ~np.isin(j, [MISSING_MARKER_FRAME,
                                                              MISSING_VIRTUAL_FRAME]))
        known = j != MISSING_VIRTUAL_FRAME
        assert np.abs(gt.joints[known] - known_joints(j[known] / 60.0) / 1000).max() < 1e-6
        np.testing.assert_allclose(seq.cameras[0].t, np.array(EXTRINSICS["C1"][1]) / 1000)
        assert abs(float(seq.image(0, "C3").mean()) - video_level(DELAYS["C3"] + j[0])) < 3
        assert seq.body["radii"]["l_shin"] == pytest.approx([0.052, 0.036])
        assert seq.body["stature_m"] == 1.78
        assert seq.body["lengths"]["l_thigh"] == pytest.approx(0.43)
    with np.load(out / "humaneva.npz") as extra:
        np.testing.assert_array_equal(extra["frames"], np.arange(6, 16))
        assert extra["endpoints"].shape == (10, 20, 3)
    with pytest.raises(HumanEvaError, match="synced frames before 6 of trial 1 are not used"):
        convert(tree, "S1", "Walking", 1, ["C1"], frames="3:10", out=tmp_path / "early")
    with pytest.raises(HumanEvaError, match="the files end at synced frame 24"):
        convert(tree, "S1", "Walking", 1, ["C1"], frames="6:99", out=tmp_path / "late")
    with pytest.warns(UserWarning, match="validate partition ends at synced frame 590"):
        convert(tree, "S1", "Walking", 1, ["C2"], frames="validate", out=tmp_path / "val")


def test_command_line_convert_and_its_errors(tree, tmp_path, capsys):
    from eetrack.cli import main

    out = tmp_path / "cli_seq"
    assert main(["humaneva", "convert", str(tree), "--subject", "S1", "--action", "Walking",
                 "--trial", "1", "--cameras", "C1,C2", "--frames", "6:12", "--out",
                 str(out)]) == 0
    with SequenceFolder.open(out) as seq:
        assert seq.camera_names == ["C1", "C2"] and seq.n_frames == 7
    assert main(["humaneva", "convert", str(tree), "--cameras", "C7", "--out",
                 str(tmp_path / "bad")]) == 2
    assert "C7" in capsys.readouterr().err
