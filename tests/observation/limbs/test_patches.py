"""The compiled limb patch maps and the cropped limb edge attribution vs the old NumPy code.

The references below are the NumPy implementations that :func:`limb_patches` and
:func:`limb_edge_points` had before their map building and their edge queries were made cheaper;
the new code must give the same bits. The appearance energy of raw patches
(:func:`raw_patch_energies`) is the one exception: the same up to float32 rounding.
"""

from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from eetrack.geometry.body import BodyShape, forward_kinematics
from eetrack.geometry.cameras import Camera
from eetrack.geometry.limbs import LIMB_JOINTS, LIMB_NAMES, LIMB_PART_INDEX, limb_projection
from eetrack.geometry.projection import contour_points, default_template, project_parts
from eetrack.observation.limbs import patches as patches_module
from eetrack.observation.limbs.appearance import EigenTemplate, fit_eigen_template
from eetrack.observation.limbs.limb_energy import appearance_energies, limb_edge_points
from eetrack.observation.limbs.patch_energy import raw_patch_energies
from eetrack.observation.limbs.patches import (
    _REMAP_MAX_ROWS,
    grey_image,
    limb_patches,
    normalise_patches,
)
from tests.poses import make_pose

SHAPE = BodyShape()


# ------------------------------------------------------------------------- old limb_patches
def reference_rows(proximal, distal, radius_px, margin):
    """The old per-limb quantities of limb_patches, as float32, and the finite flags."""
    proximal = np.asarray(proximal, dtype=np.float64)
    distal = np.asarray(distal, dtype=np.float64)
    radius_px = np.asarray(radius_px, dtype=np.float64)
    with np.errstate(all="ignore"):
        ok = np.isfinite(proximal).all(axis=1) & np.isfinite(distal).all(axis=1) & np.isfinite(
            radius_px)
        p0 = np.where(ok[:, None], proximal, 0.0)
        axis = np.where(ok[:, None], distal, 0.0) - p0
        length = np.linalg.norm(axis, axis=1, keepdims=True)
        u = np.where(length > 1e-9, axis / np.maximum(length, 1e-9), [0.0, 1.0])
        across = np.where(ok, radius_px, 0.0)[:, None] * margin * np.stack([u[:, 1], -u[:, 0]],
                                                                             1)
        return p0.astype(np.float32), axis.astype(np.float32), across.astype(np.float32), ok


def reference_maps(shape, proximal, distal, radius_px, size, margin):
    """The old NumPy map building of limb_patches: xs, ys (clipped), inside, ok."""
    H, W = shape
    h, w = size
    p0, axis, across, ok = reference_rows(proximal, distal, radius_px, margin)
    with np.errstate(all="ignore"):
        a = ((np.arange(h) + 0.5) / h).astype(np.float32)[None, :, None]
        b = (2 * (np.arange(w) + 0.5) / w - 1).astype(np.float32)[None, None, :]
        p0, axis, across = (v[:, :, None, None] for v in (p0, axis, across))
        xs = (p0[:, 0] + a * axis[:, 0] + b * across[:, 0]).reshape(-1, h * w)
        ys = (p0[:, 1] + a * axis[:, 1] + b * across[:, 1]).reshape(-1, h * w)
        inside = ((xs >= -0.5) & (xs <= W - 0.5) & (ys >= -0.5) & (ys <= H - 0.5)).mean(axis=1)
        np.clip(xs, -1, W, out=xs)
        np.clip(ys, -1, H, out=ys)
    return xs, ys, np.where(ok, inside, 0.0), ok


def reference_normalise(patches):
    patches -= patches.mean(axis=1, keepdims=True)
    norm = np.sqrt(np.einsum("nd,nd->n", patches, patches))
    patches *= np.where(norm >= 1e-3, 1 / np.maximum(norm, 1e-3), 0)[:, None]


def reference_patches(image, proximal, distal, radius_px, size=(32, 16), margin=1.2):
    """The old limb_patches (with return_inside)."""
    grey = grey_image(image)
    xs, ys, inside, ok = reference_maps(grey.shape, proximal, distal, radius_px, size, margin)
    patches = np.empty_like(xs)
    for start in range(0, xs.shape[0], _REMAP_MAX_ROWS):
        rows = slice(start, start + _REMAP_MAX_ROWS)
        patches[rows] = cv2.remap(grey, xs[rows], ys[rows], cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_REPLICATE)
    patches[~ok] = 0.0
    with np.errstate(all="ignore"):
        reference_normalise(patches)
    return patches, inside


def same_bits(a, b):
    """Equal arrays, NaN payloads and the signs of zeros included."""
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def same_map_bits(a, b):
    """:func:`same_bits` for sample maps, where a NaN is a NaN whatever its sign bit.

    The compiled map building (LLVM) need not keep the sign of a NaN that NumPy produces; only
    limbs whose coordinates overflow get NaN positions, and their patches are NaN either way.
    """
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    if a.shape != b.shape or a.dtype != b.dtype or not np.array_equal(np.isnan(a), np.isnan(b)):
        return False
    return a[~np.isnan(a)].tobytes() == b[~np.isnan(b)].tobytes()


def random_limbs(rng, n, shape):
    """Limbs on, across and off the image, with degenerate ends and radii."""
    H, W = shape
    proximal = np.column_stack([rng.uniform(-0.3 * W, 1.3 * W, n),
                                rng.uniform(-0.3 * H, 1.3 * H, n)])
    length = rng.choice([0.0, 1e-12, 1e-8, 0.5, 3.0, 40.0, 150.0, 2000.0], n)
    angle = rng.uniform(-np.pi, np.pi, n)
    distal = proximal + length[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])
    radius = rng.choice([0.0, 1e-6, 0.3, 2.5, 7.0, 25.0, 300.0, 1e5], n) * rng.uniform(0.5, 1.5,
                                                                                          n)
    k = n // 10
    # sub-pixel positions, exact pixel centres and edges
    proximal[:k] = rng.integers(-2, 12, (k, 2)) + rng.choice([0.0, 0.5, -0.5], (k, 2))
    distal[:k] = proximal[:k] + rng.integers(-6, 7, (k, 2))
    bad = rng.integers(0, n, 12)
    proximal[bad[:3], 0] = np.nan
    distal[bad[3:6], 1] = np.inf
    radius[bad[6:9]] = np.nan
    proximal[bad[9:], 1] = -np.inf
    distal[bad[9:]] = proximal[bad[9:]]  # zero-length non-finite
    return proximal, distal, radius


def make_image(rng, shape):
    H, W = shape
    yy, xx = np.mgrid[:H, :W]
    base = 120 + 60 * np.sin(xx / 7.0) * np.cos(yy / 11.0) + rng.normal(0, 20, (H, W))
    image = np.clip(np.stack([base, base * 0.8 + 30, 255 - base], axis=2), 0, 255)
    return image.astype(np.uint8)


def new_maps(monkeypatch, shape, proximal, distal, radius_px, size, margin):
    """The maps limb_patches hands to cv2.remap, and its inside fractions."""
    maps = []

    def remap(grey, xs, ys, *args, **kwargs):
        maps.append((xs.copy(), ys.copy()))
        return cv2.remap(grey, xs, ys, *args, **kwargs)

    monkeypatch.setattr(patches_module, "cv2", SimpleNamespace(
        remap=remap, **{k: getattr(cv2, k) for k in ("INTER_LINEAR", "BORDER_REPLICATE",
                                                     "cvtColor", "COLOR_BGR2GRAY")}))
    grey = np.zeros(shape, np.float32)
    with np.errstate(all="ignore"):
        _, inside = limb_patches(grey, proximal, distal, radius_px, size, margin,
                                 return_inside=True)
    monkeypatch.undo()
    D = size[0] * size[1]
    xs = np.concatenate([m[0] for m in maps]) if maps else np.empty((0, D), np.float32)
    ys = np.concatenate([m[1] for m in maps]) if maps else np.empty((0, D), np.float32)
    return xs, ys, inside


@pytest.mark.parametrize("shape", [(48, 64), (480, 640), (7, 3)])
@pytest.mark.parametrize("size, margin", [((32, 16), 1.2), ((5, 3), 0.7), ((2, 2), 3.0),
                                          ((17, 9), 1.0)])
def test_maps_bit_identical(monkeypatch, shape, size, margin):
    rng = np.random.default_rng(sum(shape) * 100 + sum(size))
    proximal, distal, radius = random_limbs(rng, 400, shape)
    finite = np.isfinite(proximal).all(1) & np.isfinite(distal).all(1) & np.isfinite(radius)
    for rows in (slice(None), finite):  # with and without non-finite limbs
        xs, ys, inside, _ = reference_maps(shape, proximal[rows], distal[rows], radius[rows],
                                           size, margin)
        got = new_maps(monkeypatch, shape, proximal[rows], distal[rows], radius[rows], size,
                       margin)
        for ref, new in zip((xs, ys, inside), got, strict=True):
            assert same_bits(ref, new)
        assert 0 < inside.mean() < 1  # some limbs inside, some across, some off the image


def test_maps_extreme_values(monkeypatch):
    """Overflow to inf in float32 and float64, NaN from 0 * inf, NaN positions in the maps."""
    proximal = np.array([[1e300, 3.0], [-1e308, 0.0], [5.0, 5.0], [2.0, 1e39], [1.0, 2.0],
                         [0.0, 0.0], [-0.0, -0.0], [3.0, 4.0], [-1e39, 1.0]])
    distal = np.array([[-1e300, 4.0], [1e308, 1e308], [5.0, 5.0], [3.0, 1e39], [1e-310, 2.0],
                       [0.0, 1e-320], [-0.0, 0.0], [3.0, 4.0 + 1e-15], [1e39, 1.0]])
    radius = np.array([2.0, 1.0, 1e39, 1.0, 1e300, 5e-324, -3.0, 2.0, 1e40])
    for size in [(4, 3), (6, 4)]:  # odd width: b_j = 0 for the middle column, 0 * inf = NaN
        ref = reference_maps((30, 40), proximal, distal, radius, size, 1.2)
        got = new_maps(monkeypatch, (30, 40), proximal, distal, radius, size, 1.2)
        assert np.isnan(ref[0]).any() or np.isnan(ref[1]).any()
        for r, g in zip(ref, got, strict=False):
            assert same_map_bits(r, g)
        image = make_image(np.random.default_rng(1), (30, 40))
        with np.errstate(all="ignore"):
            new = limb_patches(image, proximal, distal, radius, size, 1.2, return_inside=True)
        for r, g in zip(reference_patches(image, proximal, distal, radius, size, 1.2), new,
                        strict=True):  # a NaN map position gives a NaN patch: same rule
            assert same_map_bits(r, g)


@pytest.mark.parametrize("shape", [(480, 640), (40, 30)])
def test_patches_bit_identical(shape):
    rng = np.random.default_rng(11)
    image = make_image(rng, shape)
    proximal, distal, radius = random_limbs(rng, 500, shape)
    for size, margin in [((32, 16), 1.2), ((9, 5), 2.0)]:
        ref, ref_inside = reference_patches(image, proximal, distal, radius, size, margin)
        with np.errstate(all="ignore"):
            new, new_inside = limb_patches(image, proximal, distal, radius, size, margin,
                                           return_inside=True)
            alone = limb_patches(grey_image(image), proximal, distal, radius, size, margin)
        assert same_bits(ref, new) and same_bits(ref, alone)
        assert same_bits(ref_inside, new_inside)
        assert np.array_equal(ref, new) and np.array_equal(ref_inside, new_inside)


def test_patches_empty_and_chunked():
    rng = np.random.default_rng(3)
    image = make_image(rng, (60, 80))
    empty = limb_patches(image, np.empty((0, 2)), np.empty((0, 2)), np.empty(0),
                         return_inside=True)
    assert empty[0].shape == (0, 512) and empty[1].shape == (0,)
    n = _REMAP_MAX_ROWS + 70  # two cv2.remap calls
    proximal = rng.uniform(-10, 90, (n, 2))
    distal = proximal + rng.normal(0, 15, (n, 2))
    radius = rng.uniform(0.5, 6, n)
    ref, ref_inside = reference_patches(image, proximal, distal, radius, (4, 2), 1.2)
    new, new_inside = limb_patches(image, proximal, distal, radius, (4, 2), 1.2,
                                   return_inside=True)
    assert same_bits(ref, new) and same_bits(ref_inside, new_inside)


def test_normalise_unchanged():
    rng = np.random.default_rng(5)
    x = rng.normal(0, 1, (50, 512)).astype(np.float32) * rng.uniform(0, 1e3, (50, 1)).astype(
        np.float32)
    x[:5] = 7.0  # no contrast
    x[5] = 0.0
    ref, new = x.copy(), x.copy()
    reference_normalise(ref)
    normalise_patches(new)
    assert same_bits(ref, new)


# -------------------------------------------------------------------- appearance energies
def reference_distances(template, patches):
    x = np.asarray(patches, dtype=np.float32)
    xc = x - template.mean
    y = xc @ template.components
    residual = xc - y @ template.components.T
    difs = (y.astype(np.float64) ** 2 / template.eigenvalues).sum(axis=1)
    dffs = np.einsum("nd,nd->n", residual, residual).astype(np.float64) / template.rho
    return difs, dffs


def reference_appearance(proj, greys, template, max_energy, min_inside=0.5):
    N, C = proj.centres.shape[:2]
    out = np.full((N, C), float(max_energy))
    front = np.all(proj.depth[:, :, 0] > 0.05, axis=2)
    cut, kept = [], []
    for c, grey in enumerate(greys):
        if front[:, c].any():
            ends = proj.centres[front[:, c], c, 0]
            patches, inside = reference_patches(grey, ends[:, 0], ends[:, 1],
                                                proj.radius_px[front[:, c], c, 0].max(axis=1),
                                                template.size, template.margin)
            cut.append(patches)
            kept.append(inside >= min_inside)
    if cut:
        difs, dffs = reference_distances(template, np.concatenate(cut))
        energy = np.minimum((difs + dffs) / template.D, max_energy)
        out.T[front.T] = np.where(np.concatenate(kept), energy, max_energy)
    return out


def same_energies(ref, new, max_energy):
    """Equal up to float32 rounding (raw_patch_energies), the truncated ones exactly."""
    return (np.allclose(new, ref, rtol=1e-5, atol=0)
            and np.array_equal(new == max_energy, ref == max_energy))


def scene(n_cameras=3):
    return [Camera.look_at(f"C{k}", (640, 480), 700.0,
                           (4.5 * np.cos(a), 4.5 * np.sin(a), 1.4), (0, 0, 0.9))
            for k, a in enumerate(np.linspace(0.3, 0.3 + 2 * np.pi, n_cameras, endpoint=False))]


def joints_of(**angles_deg):
    return forward_kinematics(make_pose(**angles_deg), SHAPE)


def test_appearance_energies_and_distances():
    rng = np.random.default_rng(21)
    cams = scene()
    greys = [grey_image(make_image(rng, (480, 640))) for _ in cams]
    joints = joints_of(l_elbow_flexion=40, r_knee_flexion=30)
    i = 0
    proximal = joints[LIMB_JOINTS[i, 0]] + rng.normal(0, 0.05, (100, 3))
    distal = joints[LIMB_JOINTS[i, 1]] + rng.normal(0, 0.05, (100, 3))
    distal[:3] = proximal[:3]  # zero-length limbs
    proximal[3:6, 1] -= 8.0  # behind some cameras
    radii = SHAPE.radii_array()[LIMB_PART_INDEX[i]]
    proj = limb_projection(proximal, distal, radii, cams)
    train = limb_patches(greys[0], *proj.centres[:40, 0, 0].transpose(1, 0, 2),
                         proj.radius_px[:40, 0, 0].max(axis=1))
    template = fit_eigen_template(train, "forearm", components=8)
    x = rng.normal(0, 0.05, (70, template.D)).astype(np.float32)
    assert all(same_bits(r, n) for r, n in zip(reference_distances(template, x),
                                               template.distances(x), strict=True))
    # a template with C-ordered float32 components of another size
    other = EigenTemplate("shin", (32, 16), template.mean, np.ascontiguousarray(
        template.components), template.eigenvalues, template.rho, 40, 1.2)
    assert all(same_bits(r, n) for r, n in zip(reference_distances(other, x),
                                               other.distances(x), strict=True))
    ref = reference_appearance(proj, greys, template, 100.0)
    new = appearance_energies(proj, greys, template, 100.0)
    assert same_energies(ref, new, 100.0)
    assert (new < 100.0).any() and (new == 100.0).any()


def test_raw_patch_energies_equal_energy_of_normalised_patches():
    rng = np.random.default_rng(8)
    train = rng.normal(size=(40, 512)).astype(np.float32)
    normalise_patches(train)
    template = fit_eigen_template(train, "shin")
    raw = rng.uniform(0, 255, (60, 512)).astype(np.float32)
    raw[:10] = 0.3 * raw[:10] + 180.0  # bright, low contrast
    raw[10:20] = train[:10] * 500.0 + 120.0 + rng.normal(0, 0.5, (10, 512))  # training patches
    raw[20] = 0.0  # no contrast
    raw[21] = 77.0
    raw[22] = 0.0
    raw[22, :256] = 1e-5  # contrast below MIN_CONTRAST
    ref = raw.copy()
    normalise_patches(ref)
    expected = template.energy(ref)
    got = raw_patch_energies(raw, template)
    np.testing.assert_allclose(got, expected, rtol=2e-5, atol=1e-9)
    assert got[10:20].max() < got[30:].min()  # the model's patches score best
    np.testing.assert_allclose(got[20:23], float(template.mean @ template.mean) / 512 * (
        1.0 / template.rho) + (((template.components.T @ template.mean) ** 2) * (
        1 / template.eigenvalues - 1 / template.rho)).sum() / 512, rtol=1e-5)
    with pytest.raises(ValueError, match=r"shape \(N, 512\)"):
        raw_patch_energies(raw[:, :100], template)


# ----------------------------------------------------------------------- old limb_edge_points
def reference_edge_points(outline, joints, shape, cameras, band_px, n):
    template = default_template()
    proj = project_parts(np.asarray(joints, dtype=np.float64)[None], shape.radii_array(),
                         cameras)
    xy, visible = contour_points(proj, template)
    out = [[] for _ in LIMB_NAMES]
    for c in range(len(cameras)):
        ys, xs = np.nonzero(outline[c])
        model, part = xy[0, c][visible[0, c]], template.part[visible[0, c]]
        if xs.size == 0 or model.shape[0] == 0:
            for points in out:
                points.append(np.empty((0, 2)))
            continue
        pts = np.stack([xs, ys], axis=1).astype(np.float64)
        dist, nearest = cKDTree(model).query(pts, distance_upper_bound=band_px)
        near = np.isfinite(dist)
        owner = np.full(pts.shape[0], -1)
        owner[near] = part[nearest[near]]
        for i, s in enumerate(LIMB_PART_INDEX):
            mine = pts[owner == s]
            if len(mine) > n:
                mine = mine[np.linspace(0, len(mine) - 1, n).round().astype(np.int64)]
            out[i].append(mine)
    return out


def edge_images(rng, cameras, joints, density):
    """Random edges plus the body's own outline (so that every limb owns some)."""
    C = len(cameras)
    H, W = cameras[0].height, cameras[0].width
    outline = rng.random((C, H, W)) < density
    proj = project_parts(joints[None], SHAPE.radii_array(), cameras)
    xy, visible = contour_points(proj, default_template())
    for c in range(C):
        q = np.round(xy[0, c][visible[0, c]]).astype(int)
        q = q[(q[:, 0] >= 0) & (q[:, 0] < W) & (q[:, 1] >= 0) & (q[:, 1] < H)]
        outline[c, q[:, 1], q[:, 0]] = True
    return outline


@pytest.mark.parametrize("band, n", [(12.0, 40), (3.0, 1000), (0.5, 5), (40.0, 60),
                                     (np.inf, 40), (0.0, 40)])
def test_edge_points_identical(band, n):
    rng = np.random.default_rng(n + int(min(band, 99) * 10))
    cams = scene()
    joints = joints_of(l_shoulder_flexion=30, r_elbow_flexion=60, l_knee_flexion=20,
                       root_yaw=25)
    outline = edge_images(rng, cams, joints, 0.12)
    ref = reference_edge_points(outline, joints, SHAPE, cams, band, n)
    new = limb_edge_points(outline, joints, SHAPE, cams, band, n)
    total = 0
    for r_limb, n_limb in zip(ref, new, strict=True):
        assert len(r_limb) == len(n_limb) == len(cams)
        for r, g in zip(r_limb, n_limb, strict=True):
            assert same_bits(r, g)
            total += len(r)
    if 0 < band < np.inf:
        assert total > 0


def test_edge_points_off_image_and_empty():
    rng = np.random.default_rng(8)
    cams = scene()
    joints = joints_of(r_shoulder_flexion=-40)
    # the body near the image border: limbs partly or fully outside some views
    for shift in ([0.0, 0.0, 0.0], [2.5, 0.0, 0.0], [0.0, 0.0, 3.0], [30.0, 0.0, 0.0]):
        moved = joints + np.array(shift)
        outline = edge_images(rng, cams, joints, 0.05)
        outline[1] = False  # a camera without edges
        outline[2, :, :5] = True  # edges on the border column
        ref = reference_edge_points(outline, moved, SHAPE, cams, 12.0, 40)
        new = limb_edge_points(outline, moved, SHAPE, cams, 12.0, 40)
        for r_limb, n_limb in zip(ref, new, strict=True):
            for r, g in zip(r_limb, n_limb, strict=True):
                assert same_bits(r, g)


def test_appearance_energies_reuse_buffers():
    """Calls of changing sizes share the reused buffers without leaking between them."""
    rng = np.random.default_rng(31)
    cams = scene(2)
    greys = [grey_image(make_image(rng, (480, 640))) for _ in cams]
    joints = joints_of(l_knee_flexion=35)
    i = 2
    templates = {}
    for size in [(32, 16), (9, 5)]:
        proximal = joints[LIMB_JOINTS[i, 0]] + rng.normal(0, 0.03, (40, 3))
        distal = joints[LIMB_JOINTS[i, 1]] + rng.normal(0, 0.03, (40, 3))
        proj = limb_projection(proximal, distal, SHAPE.radii_array()[LIMB_PART_INDEX[i]], cams)
        train = limb_patches(greys[1], proj.centres[:, 1, 0, 0], proj.centres[:, 1, 0, 1],
                             proj.radius_px[:, 1, 0].max(axis=1), size, 1.3)
        templates[size] = fit_eigen_template(train, "shin", size, 6, 1.3)
    for n, size, away in [(150, (32, 16), 0), (7, (9, 5), 3), (400, (9, 5), 50), (60, (32, 16), 0),
                          (5, (32, 16), 5), (90, (32, 16), 90)]:
        proximal = joints[LIMB_JOINTS[i, 0]] + rng.normal(0, 0.1, (n, 3))
        distal = joints[LIMB_JOINTS[i, 1]] + rng.normal(0, 0.1, (n, 3))
        proximal[:away, 0] += 20.0  # behind a camera, or all behind
        proj = limb_projection(proximal, distal, SHAPE.radii_array()[LIMB_PART_INDEX[i]], cams)
        ref = reference_appearance(proj, greys, templates[size], 50.0, 0.7)
        new = appearance_energies(proj, greys, templates[size], 50.0, 0.7)
        assert same_energies(ref, new, 50.0)


def test_edge_points_integer_outline():
    rng = np.random.default_rng(12)
    cams = scene()
    joints = joints_of(r_knee_flexion=50, l_shoulder_abduction=40)
    outline = edge_images(rng, cams, joints, 0.2).astype(np.uint8) * 255
    ref = reference_edge_points(outline, joints, SHAPE, cams, 12.0, 40)
    new = limb_edge_points(outline, joints, SHAPE, cams, 12.0, 40)
    for r_limb, n_limb in zip(ref, new, strict=True):
        for r, g in zip(r_limb, n_limb, strict=True):
            assert same_bits(r, g)
