"""The 3D viewer page (eetrack view): its data read back in Python, and the page in Chromium.

The browser tests open the page in headless Chromium (eetrack.export.browser; `make test`
installs Debian's chromium with tools/install_chromium.sh) and check from screenshots that the
skeleton is drawn where the page's camera projects the joints, that moving the slider changes
the picture and that the page requests nothing from the network.
"""

import base64
import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from eetrack.cli import main
from eetrack.export.browser import Chromium, find_chromium
from eetrack.export.exports import ExportError, load_output
from eetrack.export.viewer import (
    IMAGE_WIDTH,
    MAX_PAGE_BYTES,
    PERSON_COLORS,
    page_data,
    render_page,
    viewer_data,
    write_viewer,
)
from eetrack.geometry.body import (
    DOF_INDEX,
    JOINT_NAMES,
    N_DOF,
    PART_NAMES,
    BodyShape,
    forward_kinematics,
)
from eetrack.geometry.cameras import Camera
from eetrack.geometry.projection import part_ends
from eetrack.io.sequence import GroundTruth, SequenceFolder, write_sequence
from tests.poses import make_pose

SHAPE = BodyShape()
T, FIRST, SIZE = 12, 3, (160, 120)
NAN_ROW, LOST_FRAME = 5, FIRST + 8  # a row not tracked at all; a frame the tracker lost
OFFSET = np.array([0.0, 0.25, 0.0])  # tracked = ground truth moved 25 cm: both visible
#: XML namespace names that three.js passes to createElementNS: strings, never requested
NAMESPACES = {"http://www.w3.org/1999/xhtml", "http://www.w3.org/2000/svg"}
WHITE = np.array([255, 255, 255])


def walk(n: int) -> np.ndarray:
    """Joints (n, 15, 3) of a subject walking along +x, swinging arms and legs."""
    s = np.linspace(0, 1, n)
    poses = np.array([make_pose(l_shoulder_flexion=50 * np.sin(7 * x),
                                r_shoulder_flexion=-50 * np.sin(7 * x),
                                l_hip_flexion=30 * np.sin(7 * x), r_hip_flexion=-30 * np.sin(7 * x),
                                l_knee_flexion=40 * x, l_elbow_flexion=80 * x) for x in s])
    poses[:, 0] = -0.6 + 1.2 * s
    poses[:, DOF_INDEX["root_yaw"]] = 0.3
    return forward_kinematics(poses, SHAPE)


def cameras(size=SIZE) -> list[Camera]:
    return [Camera.look_at(f"C{i + 1}", size, 0.9 * size[0], eye=eye, target=(0, 0, 0.9))
            for i, eye in enumerate([(5, 0, 1.6), (0, 5, 1.6), (-4, -3, 2.0)])]


def sequence_folder(path, n: int, images) -> SequenceFolder:
    gt = GroundTruth(walk(n))
    return write_sequence(path, cameras(images[0].shape[1::-1]),
                          ([images[t % len(images)]] * 3 for t in range(n)), gt, fps=25,
                          image_format="jpg")


def write_output(folder, sequence, n_rows: int, first: int = FIRST):
    """An output folder like eetrack track's: the ground truth moved by OFFSET, one row NaN."""
    folder.mkdir(parents=True)
    frames = np.arange(first, first + n_rows)
    joints = walk(first + n_rows + 2)[frames] + OFFSET
    joints[NAN_ROW] = np.nan
    np.savez(folder / "joints.npz", joints=joints, frames=frames,
             joint_names=np.array(JOINT_NAMES), poses=np.zeros((n_rows, N_DOF)))
    evaluated = frames[1:]
    report = {"method": "ee", "sequence": str(sequence), "frames": frames.tolist(),
              "cameras": ["C1", "C2", "C3"], "status": "complete",
              "lost_frames": [LOST_FRAME], "evaluated_frames": evaluated.tolist(),
              "per_frame_error_mm": [None if t == first + NAN_ROW else 250.0 + t
                                     for t in evaluated],
              "body_lengths_m": SHAPE.lengths,
              "body_radii_m": {k: list(v) for k, v in SHAPE.radii.items()}}
    (folder / "report.json").write_text(json.dumps(report))
    return folder, joints


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A small sequence (3 cameras) and an output folder of it; the output's joints."""
    root = tmp_path_factory.mktemp("viewer")
    images = [np.full((SIZE[1], SIZE[0], 3), v, np.uint8) for v in (60, 90)]
    seq = sequence_folder(root / "seq", FIRST + T + 2, images)
    out, joints = write_output(root / "out", seq, T)
    return seq, out, joints


@pytest.fixture(scope="module")
def page(run, tmp_path_factory):
    seq, out, _ = run
    return write_viewer(out, tmp_path_factory.mktemp("page") / "view.html", sequence=seq)


def unflatten(values, shape) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=np.float64).reshape(shape)


# ------------------------------------------------------------------------ the page's data
def test_the_page_data_round_trips(run, page):
    joints = run[2]
    data = page_data(page.read_text(encoding="utf-8"))
    assert data["frames"] == list(range(FIRST, FIRST + T))
    assert data["fps"] == 25.0 and data["joint_names"] == list(JOINT_NAMES)
    assert [p["name"] for p in data["parts"]] == list(PART_NAMES)
    (person,) = data["people"]
    tracked = unflatten(person["joints"], (T, 15, 3))
    np.testing.assert_allclose(tracked, joints, atol=1e-4)  # NaN where NaN: the lost row
    assert np.isnan(tracked[NAN_ROW]).all() and np.isfinite(np.delete(tracked, NAN_ROW, 0)).all()
    radii = unflatten(person["cone_radii"], (len(PART_NAMES), 2))
    np.testing.assert_allclose(radii, SHAPE.radii_array(), atol=1e-4)
    ends = unflatten(person["cone_ends"], (T, len(PART_NAMES), 2, 3))
    finite = np.isfinite(joints).all(axis=(1, 2))
    np.testing.assert_allclose(ends[finite], part_ends(joints[finite], SHAPE.radii_array()),
                               atol=1e-4)
    gt = unflatten(data["groundtruth"]["joints"], (T, 15, 3))
    np.testing.assert_allclose(gt, walk(FIRST + T + 2)[FIRST:FIRST + T], atol=1e-4)
    lost = np.flatnonzero(data["lost"]).tolist()
    assert lost == sorted([NAN_ROW, LOST_FRAME - FIRST])
    errors = unflatten(data["error_mm"], (T,))
    assert np.isnan(errors[[0, NAN_ROW]]).all()  # the first frame is not evaluated
    np.testing.assert_allclose(errors[6], 250.0 + FIRST + 6)


def test_the_cameras_are_frusta_through_the_image_corners(run, page):
    seq, _, _ = run
    data = page_data(page.read_text(encoding="utf-8"))
    with SequenceFolder.open(seq) as sequence:
        assert [c["name"] for c in data["cameras"]] == sequence.camera_names
        for cam, entry in zip(sequence.cameras, data["cameras"], strict=True):
            centre = np.array(entry["centre"])
            px, depth = cam.project(centre[None] + 1e-3 * cam.R[2], return_depth=True)
            assert depth[0] == pytest.approx(1e-3, abs=1e-5)  # on the optical centre
            corners = unflatten(entry["corners"], (4, 3))
            px, depth = cam.project(corners, return_depth=True)
            w, h = cam.size
            np.testing.assert_allclose(px, [[0, 0], [w, 0], [w, h], [0, h]], atol=0.05)
            assert (depth > 0.1).all()


def test_the_page_is_self_contained(run, page):
    html = page.read_text(encoding="utf-8")
    assert not re.search(r"<script[^>]*\bsrc=|<link\b|<iframe\b|@import|\bimport\s*\(", html)
    urls = set(re.findall(r"(?:https?|ftp|wss?)://[^\s\"'()<>]*", html))
    assert urls <= NAMESPACES, urls - NAMESPACES
    assert "THREE.OrbitControls" in html and "Copyright" in html  # three.js and its licence
    assert "default-src 'none'" in html  # the page's policy forbids any load
    data = page_data(html)
    assert all(url.startswith("data:image/jpeg;base64,") for c in data["images"]["cameras"]
               for url in c)


def test_the_images_are_downscaled_jpegs_of_every_camera_and_frame(run, page):
    data = page_data(page.read_text(encoding="utf-8"))
    assert [len(c) for c in data["images"]["cameras"]] == [T] * 3
    jpeg = base64.b64decode(data["images"]["cameras"][1][4].split(",", 1)[1])
    image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (SIZE[1], SIZE[0], 3)  # smaller than IMAGE_WIDTH: kept as is
    assert (np.abs(image.astype(int) - 60).max(axis=-1) > 60).sum() > 50, "the model is drawn"


def test_a_100_frame_3_camera_page_stays_under_the_limit(tmp_path):
    rng = np.random.default_rng(0)  # noise in 2x2 blocks: a worst case for downscaled JPEG
    noise = [np.repeat(np.repeat(rng.integers(0, 256, (180, 240, 3), dtype=np.uint8), 2, 0),
                       2, 1) for _ in range(3)]
    seq = sequence_folder(tmp_path / "seq", 102, noise)
    out, _ = write_output(tmp_path / "out", seq, 100, first=1)
    page = write_viewer(out, tmp_path / "view.html", sequence=seq)
    assert page.stat().st_size < MAX_PAGE_BYTES
    data = page_data(page.read_text(encoding="utf-8"))
    assert [len(c) for c in data["images"]["cameras"]] == [100] * 3
    assert 100 < data["images"]["width"] <= IMAGE_WIDTH
    small = viewer_data(load_output(out, seq), SequenceFolder.open(seq), images=True,
                        image_budget_bytes=2_000_000)
    assert small["images"]["width"] < data["images"]["width"]
    assert len(json.dumps(small["images"])) < 2_000_000


def test_without_a_sequence_the_page_has_the_result_only(tmp_path):
    moved = tmp_path / "moved"
    write_output(moved, tmp_path / "no_such_sequence", T)
    with pytest.warns(UserWarning, match=r"no_such_sequence is not reachable from here: the page "
                      r"has no cameras, images or ground truth and plays at 60 fps"):
        data = page_data(write_viewer(moved).read_text(encoding="utf-8"))
    assert data["cameras"] == [] and data["images"] is None and data["groundtruth"] is None
    assert np.isfinite(unflatten(data["error_mm"], (T,))[1])  # report.json's errors
    with pytest.raises(ExportError, match="no such sequence folder"):
        write_viewer(moved, sequence=tmp_path / "nowhere")


def test_a_sequence_of_other_cameras_is_refused(run, tmp_path):
    seq, _, _ = run
    other, _ = write_output(tmp_path / "other", seq, T)
    report = json.loads((other / "report.json").read_text())
    (other / "report.json").write_text(json.dumps({**report, "cameras": ["a", "b"]}))
    with pytest.raises(ExportError, match="another sequence"):
        write_viewer(other, tmp_path / "v.html", sequence=seq)


def test_eetrack_view_writes_the_page(run, tmp_path, capsys):
    seq, out, _ = run
    target = tmp_path / "page.html"
    assert main(["view", str(out), "--out", str(target), "--sequence", str(seq)]) == 0
    assert "page.html" in capsys.readouterr().out
    assert page_data(target.read_text(encoding="utf-8"))["images"] is not None
    assert main(["view", str(tmp_path / "nothing"), "--out", str(target)]) == 2
    err = capsys.readouterr().err
    assert "eetrack view: error:" in err and "no such output folder" in err
    assert main(["view", str(out), "--out", str(target), "--screenshot", "x.png",
                 "--size", "big"]) == 2
    assert "--size must look like 1280x720" in capsys.readouterr().err


@pytest.mark.parametrize("target", ["{out}/report.json", "{out}/joints.npz",
                                    "{seq}/calibration.toml", "{tmp}/page.txt"])
def test_eetrack_view_never_writes_over_a_results_or_input_file(target, run, tmp_path, capsys):
    seq, out, _ = run
    path = Path(target.format(out=out, seq=seq, tmp=tmp_path))
    if not path.exists():
        path.write_text("the user's")
    before = path.read_bytes()
    assert main(["view", str(out), "--out", str(path), "--overwrite"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "needs the suffix .html" in err
    assert path.read_bytes() == before


def test_eetrack_view_keeps_a_users_page_without_overwrite(run, tmp_path, capsys):
    seq, out, _ = run
    mine = tmp_path / "notes.html"
    mine.write_text("<p>my notes</p>")
    assert main(["view", str(out), "--out", str(mine)]) == 2
    assert "exists; pass --overwrite" in capsys.readouterr().err
    assert mine.read_text() == "<p>my notes</p>"
    assert main(["view", str(out), "--out", str(mine), "--overwrite"]) == 0
    assert "eetrack" in mine.read_text(encoding="utf-8")
    inside = seq / "view.html"  # the sequence is an input: never written
    assert main(["view", str(out), "--out", str(inside), "--sequence", str(seq),
                 "--overwrite"]) == 2
    assert not inside.exists()
    assert main(["view", str(out)]) == 0 and (out / "view.html").is_file()  # its own folder
    assert main(["view", str(out)]) == 0  # replaced freely there


# ------------------------------------------------------------------------ in Chromium
@pytest.fixture(scope="module")
def browser():
    if find_chromium() is None:
        pytest.skip("no chromium found: `make test` installs Debian's chromium "
                    "(tools/install_chromium.sh, as root); or set EETRACK_CHROMIUM")
    with Chromium(1100, 700) as chromium:
        yield chromium


def projected(browser, points: np.ndarray) -> np.ndarray:
    """Screen pixels (N, 2) of world points (N, 3) through the page's three.js camera."""
    view = browser.evaluate("window.eetrackViewer.view()")
    P = np.array(view["projection"]).reshape(4, 4).T  # three.js matrices are column-major
    V = np.array(view["world_to_camera"]).reshape(4, 4).T
    clip = (P @ V @ np.c_[points, np.ones(len(points))].T).T
    ndc = clip[:, :2] / clip[:, 3:]
    left, top, width, height = view["canvas"]
    return np.c_[left + (ndc[:, 0] + 1) / 2 * width, top + (1 - ndc[:, 1]) / 2 * height]


def near(image: np.ndarray, xy: np.ndarray, color, tolerance: int = 40, r: int = 1) -> bool:
    """Whether a pixel of ``color`` lies within ``r`` pixels of ``xy``."""
    x, y = np.round(xy).astype(int)
    patch = image[y - r:y + r + 1, x - r:x + r + 1].reshape(-1, 3).astype(int)
    return bool((np.abs(patch - color).max(axis=1) <= tolerance).any())


def test_the_page_draws_the_skeleton_where_its_camera_projects_the_joints(run, page, browser):
    _, _, joints = run
    browser.open(page)
    assert browser.evaluate("window.eetrackViewer.setFrame(2)") == 2
    image = browser.screenshot()
    px = projected(browser, joints[2])
    h, w = image.shape[:2]
    assert ((px >= 0) & (px < [w, h])).all(), "every joint is in view"
    hits = [near(image, p, WHITE) for p in px]
    assert all(hits), [JOINT_NAMES[j] for j in np.flatnonzero(~np.array(hits))]
    truth = walk(FIRST + T + 2)[FIRST + 2]
    green = np.array([60, 255, 60])
    gt_px = projected(browser, truth)
    apart = np.linalg.norm(gt_px[:, None] - px[None], axis=-1).min(axis=1) > 12
    assert apart.sum() >= 5
    assert all(near(image, p, green) for p in gt_px[apart]), "the ground truth is drawn"
    browser.evaluate("document.getElementById('beside').click()")  # the truth moved aside
    beside = browser.screenshot()
    assert not all(near(beside, p, green) for p in gt_px[apart])
    assert all(near(beside, p, WHITE) for p in px)
    # a control: away from the joints the skeleton's colour is not where it is looked for
    empty = px.mean(axis=0) + np.array([0, -250])
    assert not near(image, empty, WHITE, r=3)
    assert not [m for m in browser.console if m.startswith("exception")]


def test_moving_the_slider_changes_the_picture(run, page, browser):
    _, _, joints = run
    browser.open(page)
    before = browser.screenshot()
    browser.evaluate("(() => { const s = document.getElementById('slider'); s.value = '9';"
                     " s.dispatchEvent(new Event('input')); })()")
    assert browser.evaluate("window.eetrackViewer.frame()") == 9
    assert f"frame {FIRST + 9} " in browser.evaluate("document.getElementById('frameinfo')"
                                                     ".textContent")
    after = browser.screenshot()
    changed = (np.abs(after.astype(int) - before).max(axis=-1) > 30)
    assert changed[:500, :700].sum() > 500, "the 3D view changed"
    assert all(near(after, p, WHITE) for p in projected(browser, joints[9]))
    src = browser.evaluate("document.querySelector('#side img').src")
    assert src == page_data(page.read_text(encoding="utf-8"))["images"]["cameras"][0][9]
    for key, frame in (("ArrowRight", 10), ("ArrowLeft", 9), ("End", T - 1), ("Home", 0)):
        browser.send("Input.dispatchKeyEvent", type="keyDown", key=key, code=key)
        browser.send("Input.dispatchKeyEvent", type="keyUp", key=key, code=key)
        assert browser.evaluate("window.eetrackViewer.frame()") == frame, key
    browser.evaluate(f"window.eetrackViewer.setFrame({NAN_ROW})")  # a lost row: no skeleton
    assert "LOST" in browser.evaluate("document.getElementById('frameinfo').textContent")


def test_orbit_and_zoom_move_the_view(run, page, browser):
    _, _, joints = run
    browser.open(page)
    spread = np.ptp(projected(browser, joints[0]), axis=0).max()
    x, y = projected(browser, joints[0]).mean(axis=0)
    mouse = {"x": float(x), "y": float(y)}
    browser.send("Input.dispatchMouseEvent", type="mouseWheel", deltaX=0, deltaY=-600, **mouse)
    browser.evaluate("new Promise(r => setTimeout(r, 100))")
    zoomed = np.ptp(projected(browser, joints[0]), axis=0).max()
    assert zoomed > 1.2 * spread, "the wheel zooms in"
    before = projected(browser, joints[0])
    browser.send("Input.dispatchMouseEvent", type="mousePressed", button="left", clickCount=1,
                 **mouse)
    for dx in (20, 60, 120):
        browser.send("Input.dispatchMouseEvent", type="mouseMoved", button="left", buttons=1,
                     x=mouse["x"] + dx, y=mouse["y"])
    browser.send("Input.dispatchMouseEvent", type="mouseReleased", button="left", clickCount=1,
                 x=mouse["x"] + 120, y=mouse["y"])
    after = projected(browser, joints[0])
    assert np.abs(after - before).max() > 10, "dragging orbits the camera"


def test_the_page_makes_no_network_request(page, browser, tmp_path):
    browser.requests.clear()
    browser.open(page)
    browser.evaluate("window.eetrackViewer.setFrame(7)")
    browser.evaluate("document.getElementById('play').click()")
    browser.evaluate("new Promise(r => setTimeout(r, 400))")  # a few frames of playing
    assert browser.evaluate("window.eetrackViewer.frame()") > 7, "play advances the frames"
    own = page.resolve().as_uri()
    assert own in browser.requests
    others = [u for u in browser.requests if u != own and not u.startswith("data:")]
    assert others == []
    # a control: the check sees requests (a page that makes one, and fails, as all do here)
    control = tmp_path / "control.html"
    control.write_text('<img src="http://192.0.2.1/x.png"><script>window.done = 1</script>')
    browser.open(control, ready="window.done")
    browser.evaluate("new Promise(r => setTimeout(r, 300))")
    assert "http://192.0.2.1/x.png" in browser.requests


def test_several_people_are_drawn_in_their_colours(run, page, browser, tmp_path):
    _, _, joints = run
    data = page_data(page.read_text(encoding="utf-8"))
    name = "second </script><!-- & <b>"  # text that must not end or change the page
    second = dict(data["people"][0], name=name, color=PERSON_COLORS[1])
    shift = np.array([0.0, -0.9, 0.0])  # a second person 0.9 m beside the first
    second["joints"] = [None if v is None else round(v + shift[i % 3], 4)
                        for i, v in enumerate(second["joints"])]
    data["people"].append(second)
    several = tmp_path / "several.html"
    several.write_text(render_page(data), encoding="utf-8")
    assert page_data(several.read_text(encoding="utf-8")) == data
    browser.open(several)
    browser.evaluate("window.eetrackViewer.setFrame(3)")
    image = browser.screenshot()
    yellow = np.array([int(PERSON_COLORS[1][k:k + 2], 16) for k in (1, 3, 5)])
    assert all(near(image, p, WHITE) for p in projected(browser, joints[3]))
    assert all(near(image, p, yellow) for p in projected(browser, joints[3] + shift))
    assert name in browser.evaluate("document.getElementById('legend').textContent")


def test_eetrack_view_takes_a_screenshot(run, browser, tmp_path):
    seq, out, _ = run
    png = tmp_path / "shot.png"
    assert main(["view", str(out), "--out", str(tmp_path / "v.html"), "--sequence", str(seq),
                 "--screenshot", str(png), "--frame", "4"]) == 0
    image = cv2.imread(str(png))
    assert image.shape == (720, 1280, 3) and image.std() > 5


def test_the_demo_writes_a_viewer_page_for_both_runs(tmp_path, monkeypatch, capsys):
    from eetrack.pipeline import run as pipeline_run

    def fake_track(seq_path, config, out, **kwargs):  # the demo's runs, not tracked
        with SequenceFolder.open(seq_path) as seq:
            joints = seq.groundtruth.joints
        out = Path(out)
        out.mkdir()
        np.savez(out / "joints.npz", joints=joints, frames=np.arange(len(joints)))
        report = {"method": config.method, "sequence": str(seq_path), "status": "complete",
                  "frames": list(range(len(joints))), "seconds_per_frame": 0.1,
                  "likelihood_evaluations_per_frame": 1.0}
        (out / "report.json").write_text(json.dumps(report))
        return report

    monkeypatch.setattr(pipeline_run, "run_sequence", fake_track)
    assert main(["demo", "--out", str(tmp_path / "demo"), "--frames", "3"]) == 0
    for run_name, method in (("track_apf", "apf"), ("track_ee_prior", "ee")):
        page = tmp_path / "demo" / run_name / "view.html"
        data = page_data(page.read_text(encoding="utf-8"))
        assert data["people"][0]["name"] == f"tracked ({method})"
        assert len(data["cameras"]) == 3 and data["groundtruth"] is not None
        assert [len(c) for c in data["images"]["cameras"]] == [3, 3, 3]
    assert capsys.readouterr().out.count("3D viewer: ") == 2


def test_without_errors_in_the_report_the_page_computes_them(run, tmp_path):
    seq, _, _ = run
    bare, _ = write_output(tmp_path / "bare", seq, T)
    report = json.loads((bare / "report.json").read_text())
    del report["per_frame_error_mm"], report["evaluated_frames"]
    (bare / "report.json").write_text(json.dumps(report))
    errors = unflatten(page_data(write_viewer(bare).read_text(encoding="utf-8"))["error_mm"],
                       (T,))
    assert np.isnan(errors[NAN_ROW])
    np.testing.assert_allclose(np.delete(errors, NAN_ROW), 1000 * np.linalg.norm(OFFSET),
                               atol=0.1)  # every joint OFFSET from the ground truth
