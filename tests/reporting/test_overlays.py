"""Tests of the image overlays: cone overlays, skeletons, grids, sequence overlays, video."""

import cv2
import numpy as np
import pytest

from eetrack.geometry.body import (
    DOF_INDEX,
    JOINT_NAMES,
    N_DOF,
    PART_NAMES,
    BodyShape,
    forward_kinematics,
)
from eetrack.geometry.cameras import Camera
from eetrack.geometry.projection import contour_points, default_template, label_image, project_parts
from eetrack.io.sequence import GroundTruth, SequenceFolder, write_sequence
from eetrack.reporting.overlays import (
    GROUNDTRUTH_COLOR,
    PART_COLORS,
    SKELETON_BONES,
    draw_cones,
    draw_skeleton,
    overlay_grid,
    overlay_video,
    save_overlays,
    tile_images,
)

SHAPE = BodyShape()
SIZE = (320, 240)


def standing_joints(**angles) -> np.ndarray:
    """A person standing at the origin facing +x (joint angles in radians by name), (15, 3)."""
    pose = np.zeros(N_DOF)
    pose[2] = 0.95
    for name, value in angles.items():
        pose[DOF_INDEX[name]] = value
    return forward_kinematics(pose, SHAPE)


def front_camera(name="C1", eye=(4, 0, 1.5)) -> Camera:
    return Camera.look_at(name, SIZE, 380, eye=eye, target=(0, 0, 0.9))


def black() -> np.ndarray:
    return np.zeros((SIZE[1], SIZE[0], 3), np.uint8)


def project(camera=None, joints=None):
    joints = standing_joints() if joints is None else joints
    return project_parts(joints[None], SHAPE.radii_array(), [camera or front_camera()])


def changed(out: np.ndarray, before: np.ndarray) -> np.ndarray:
    return (out != before).any(axis=-1)


def distance_map(points: np.ndarray) -> np.ndarray:
    """(H, W) distance of every pixel to the nearest of points (M, 2) (x, y), +-0.71 px."""
    mask = np.full((SIZE[1], SIZE[0]), 255, np.uint8)
    ij = np.round(points).astype(int)
    ij = ij[(ij >= 0).all(axis=1) & (ij[:, 0] < SIZE[0]) & (ij[:, 1] < SIZE[1])]
    mask[ij[:, 1], ij[:, 0]] = 0
    return cv2.distanceTransform(mask, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


def dense_contour(proj, visible_only=True) -> np.ndarray:
    """Contour samples about 0.2 px apart, shape (M, 2)."""
    xy, visible = contour_points(proj, default_template(density=20))
    return xy[0, 0][visible[0, 0]] if visible_only else xy[0, 0].reshape(-1, 2)


# ------------------------------------------------------------------------------- draw_cones
def test_draw_cones_draws_only_along_the_visible_contour():
    proj, template = project(), default_template()
    image = black()
    out = draw_cones(image, proj, 0, 0, template, legend=False)
    assert out.shape == image.shape and out.dtype == np.uint8
    assert not image.any(), "the input image must not be modified"
    ys, xs = np.nonzero(changed(out, image))
    assert xs.size > 300
    d = distance_map(dense_contour(proj))[ys, xs]
    assert d.max() < 2.5, f"pixel drawn {d.max():.1f} px from the visible contour"
    # every visible sample is drawn on
    xy, visible = contour_points(proj, template)
    samples = np.round(xy[0, 0][visible[0, 0]]).astype(int)
    assert changed(out, image)[samples[:, 1], samples[:, 0]].all()
    # far from the body (image corners, the floor between the feet and the image edge) unchanged
    assert not out[:20].any() and not out[-20:].any() and not out[:, :60].any()


def test_draw_cones_leaves_hidden_contour_out():
    # seen from its left with the left arm raised forward: the right arm is behind the torso
    side = front_camera(eye=(0, 4, 1.5))
    proj = project(side, standing_joints(l_shoulder_flexion=np.pi / 2))
    template = default_template()
    xy, visible = contour_points(proj, template)
    hidden = ~visible[0, 0] & (template.part == PART_NAMES.index("r_forearm"))
    assert hidden.sum() == (template.part == PART_NAMES.index("r_forearm")).sum()
    px = np.round(xy[0, 0][hidden]).astype(int)
    assert distance_map(dense_contour(proj))[px[:, 1], px[:, 0]].min() > 5
    out = draw_cones(black(), proj, 0, 0, template, legend=False)
    assert changed(out, black()).sum() > 300
    assert not out[px[:, 1], px[:, 0]].any(), "hidden contour samples were drawn"


def test_left_and_right_limbs_have_warm_and_cool_colours():
    proj, template = project(), default_template()
    out = draw_cones(black(), proj, 0, 0, template, thickness=3, legend=False)
    xy, visible = contour_points(proj, template)
    colours = {}
    for name in ("l_forearm", "r_forearm"):
        idx = np.flatnonzero((template.part == PART_NAMES.index(name)) & visible[0, 0]
                             & (template.kind < 2))
        x, y = np.round(xy[0, 0, idx[len(idx) // 2]]).astype(int)
        colours[name] = out[y, x].astype(int)
        assert np.abs(colours[name] - PART_COLORS[name]).max() <= 40, (name, colours[name])
    b, _, r = colours["l_forearm"]
    assert r > b + 100, f"left forearm not warm: BGR {colours['l_forearm']}"
    b, _, r = colours["r_forearm"]
    assert b > r + 100, f"right forearm not cool: BGR {colours['r_forearm']}"


def test_single_colour_mode_uses_that_colour_only():
    out = draw_cones(black(), project(), 0, 0, default_template(), color_by_part=False,
                     color=(0, 0, 255), thickness=2)
    drawn = out[changed(out, black())]
    assert drawn.size and not drawn[:, :2].any(), "only the red channel may be drawn"


def test_fill_blends_the_occlusion_aware_labels():
    proj = project()
    out = draw_cones(black(), proj, 0, 0, default_template(), fill_alpha=0.5, legend=False)
    labels = label_image(proj, 0, 0, SIZE)
    outline = distance_map(dense_contour(proj))
    ys, xs = np.nonzero((labels >= 0) & (outline > 3))
    assert ys.size > 500
    palette = np.array([PART_COLORS[p] for p in PART_NAMES])
    expected = np.round(0.5 * palette[labels[ys, xs]])
    assert np.abs(out[ys, xs] - expected).max() <= 1
    assert not out[(labels < 0) & (outline > 3)].any(), "background must stay black"


def test_legend_is_written_in_the_top_left_corner():
    proj = project()
    with_legend = draw_cones(black(), proj, 0, 0, default_template())
    without = draw_cones(black(), proj, 0, 0, default_template(), legend=False)
    diff = changed(with_legend, without)
    assert diff[:40, :120].sum() > 50
    assert not diff[120:].any()


def test_draw_cones_picks_the_pose_and_camera():
    cameras = [front_camera("C1"), front_camera("C2", eye=(0, 4, 1.5))]
    joints = np.stack([standing_joints(), standing_joints(l_shoulder_flexion=np.pi / 2)])
    both = project_parts(joints, SHAPE.radii_array(), cameras)
    alone = project(cameras[1], joints[1])
    out = draw_cones(black(), both, 1, 1, default_template())
    assert (out == draw_cones(black(), alone, 0, 0, default_template())).all()
    assert (out != draw_cones(black(), both, 0, 1, default_template())).any()


def test_draw_cones_rejects_bad_input():
    proj = project()
    with pytest.raises(ValueError, match="uint8 BGR"):
        draw_cones(np.zeros((240, 320)), proj, 0, 0, default_template())
    with pytest.raises(ValueError, match="out of range"):
        draw_cones(black(), proj, 0, 1, default_template())
    with pytest.raises(ValueError, match="fill_alpha"):
        draw_cones(black(), proj, 0, 0, default_template(), fill_alpha=2.0)


# ---------------------------------------------------------------------------- draw_skeleton
def test_draw_skeleton_draws_joints_and_bones_and_skips_missing_joints():
    camera = front_camera()
    px = camera.project(standing_joints())
    px[JOINT_NAMES.index("head")] = np.nan
    out = draw_skeleton(black(), px, radius=3)
    ys, xs = np.nonzero(changed(out, black()))
    # every drawn pixel lies on a bone or a joint circle (radius 3, anti-aliased: within 5 px)
    ok_bones = [b for b in SKELETON_BONES if np.isfinite(px[b]).all()]
    assert len(ok_bones) == len(SKELETON_BONES) - 1
    t = np.linspace(0, 1, 200)[:, None]
    bones = np.concatenate([px[a] + t * (px[b] - px[a]) for a, b in ok_bones])
    assert distance_map(bones)[ys, xs].max() <= 5.5
    for j in np.flatnonzero(np.isfinite(px).all(axis=1)):  # every joint has its circle
        x, y = np.round(px[j]).astype(int)
        assert (out[y - 4:y + 5, x - 4:x + 5, 1] > 100).sum() >= 8, JOINT_NAMES[j]
    assert np.abs(out[ys, xs].astype(int).max(axis=0) - GROUNDTRUTH_COLOR).max() <= 8
    # nothing drawn towards the missing head (it lies about 45 px above the thorax)
    thorax = px[JOINT_NAMES.index("thorax")]
    head_zone = out[:int(thorax[1]) - 8]
    assert not head_zone.any()
    with pytest.raises(ValueError, match=r"\(15, 2\)"):
        draw_skeleton(black(), px[:10])


# ------------------------------------------------------------------------------------ grids
def test_tile_images_layout_resize_and_labels(tmp_path):
    tiles = [np.full((240, 320, 3), v, np.uint8) for v in (50, 100, 150)]
    grid = tile_images(tiles)
    assert grid.shape == (480, 640, 3)
    assert grid[10, 10, 0] == 50 and grid[10, 330, 0] == 100 and grid[250, 10, 0] == 150
    assert not grid[250:, 320:].any(), "the missing fourth tile must stay black"
    small = tile_images(tiles, max_width=320)
    assert small.shape == (240, 320, 3)
    path = overlay_grid(tiles, tmp_path / "grid.png", labels=["C1", "C2", "C3"], max_width=320)
    labelled = cv2.imread(str(path))
    assert labelled.shape == (240, 320, 3)
    assert (labelled[90:120, :40] != small[90:120, :40]).any(), "label C1 not written"
    assert (labelled[:60] == small[:60]).all(), "labels belong at the bottom of each tile"
    with pytest.raises(ValueError, match="2 labels for 3 images"):
        tile_images(tiles, ["a", "b"])
    with pytest.raises(ValueError, match="no images"):
        tile_images([])


# ------------------------------------------------------------------------- sequence overlays
@pytest.fixture
def sequence(tmp_path):
    cameras = [front_camera("C1"), front_camera("C2", eye=(0, 4, 1.5))]
    frames = [[np.full((SIZE[1], SIZE[0], 3), 30, np.uint8)] * 2 for _ in range(5)]
    gt = GroundTruth(np.repeat(standing_joints()[None], 5, axis=0))
    with SequenceFolder.open(write_sequence(tmp_path / "seq", cameras, frames, gt, fps=25)) as seq:
        yield seq


def test_save_overlays_writes_evenly_spaced_grids(sequence, tmp_path):
    joints = np.repeat(standing_joints()[None], 5, axis=0)
    joints[1] = np.nan  # a lost frame draws no cones but must not fail
    paths = save_overlays(sequence, joints, np.arange(5), SHAPE, tmp_path / "out", max_frames=3,
                          groundtruth=sequence.groundtruth)
    assert [p.name for p in paths] == [f"overlay_{t:06d}.png" for t in (0, 2, 4)]
    image = cv2.imread(str(paths[0]))
    assert image.shape == (SIZE[1], 2 * SIZE[0], 3)
    body = image[120:220].reshape(-1, 3).astype(int)  # below the legend, above the labels
    for name in ("l_forearm", "r_shin"):
        assert (np.abs(body - PART_COLORS[name]).max(axis=1) < 60).sum() > 10, name
    assert (np.abs(body - GROUNDTRUTH_COLOR).max(axis=1) < 60).sum() > 10
    lost = save_overlays(sequence, joints, np.arange(5), SHAPE, tmp_path / "lost", every=1,
                         max_frames=2)
    assert [p.name for p in lost] == ["overlay_000000.png", "overlay_000001.png"]
    assert (cv2.imread(str(lost[1]))[120:220] == 30).all(), "a lost frame shows the bare image"


def test_the_empty_fourth_tile_shows_the_frame_in_3d(tmp_path):
    cameras = [front_camera("C1"), front_camera("C2", eye=(0, 4, 1.5)),
               front_camera("C3", eye=(-4, 0, 1.5))]
    frames = [[np.full((SIZE[1], SIZE[0], 3), 30, np.uint8)] * 3 for _ in range(2)]
    joints = np.repeat(standing_joints()[None], 2, axis=0)
    with SequenceFolder.open(write_sequence(tmp_path / "seq", cameras, frames)) as seq:
        (path,) = save_overlays(seq, joints, np.arange(2), SHAPE, tmp_path / "out", max_frames=1,
                                groundtruth=joints + np.array([0.3, 0, 0]))
    image = cv2.imread(str(path))
    assert image.shape == (2 * SIZE[1], 2 * SIZE[0], 3)
    tile = image[SIZE[1]:, SIZE[0]:].reshape(-1, 3).astype(int)
    assert (tile.max(axis=1) > 0).mean() > 0.9, "the fourth tile is no longer black"
    for color in (PART_COLORS["l_shin"], PART_COLORS["r_upperarm"], GROUNDTRUTH_COLOR):
        assert (np.abs(tile - color).max(axis=1) < 50).sum() > 5, color
    bones = np.abs(image[SIZE[1]:, :SIZE[0]].reshape(-1, 3).astype(int) - PART_COLORS["l_shin"])
    assert (bones.max(axis=1) < 50).sum() > 5  # the third camera's view is still there


def test_save_overlays_rejects_bad_input(sequence, tmp_path):
    joints = np.repeat(standing_joints()[None], 5, axis=0)
    with pytest.raises(ValueError, match="frames must be 5 integer"):
        save_overlays(sequence, joints, np.arange(4), SHAPE, tmp_path)
    with pytest.raises(ValueError, match="out of range"):
        save_overlays(sequence, joints, np.arange(5) + 1, SHAPE, tmp_path)
    with pytest.raises(ValueError, match=r"shape \(T, 15, 3\)"):
        save_overlays(sequence, joints[:, :10], np.arange(5), SHAPE, tmp_path)
    with pytest.raises(ValueError, match="ground truth joints"):
        save_overlays(sequence, joints, np.arange(5), SHAPE, tmp_path, groundtruth=joints[:2])


def test_overlay_video_has_every_frame(sequence, tmp_path):
    joints = np.repeat(standing_joints()[None], 5, axis=0)
    path = overlay_video(sequence, joints[1:4], np.arange(1, 4), SHAPE, tmp_path / "v.mp4",
                         groundtruth=joints[1:4])
    capture = cv2.VideoCapture(str(path))
    try:
        count = 0
        while True:
            ok, frame = capture.read()
            if not ok:
                break
            assert frame.shape == (SIZE[1], 2 * SIZE[0], 3)
            count += 1
    finally:
        capture.release()
    assert count == 3
