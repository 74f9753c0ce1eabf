"""The compiled kernels (point grid, chamfer runs, projection, kinematics) vs plain NumPy."""

import numpy as np
import pytest

from eetrack.geometry.body import (
    DOFS,
    N_DOF,
    PART_NAMES,
    BodyShape,
    forward_kinematics,
    pose_limits,
    root_rotation,
    rot_x,
    rot_y,
    rot_z,
)
from eetrack.geometry.cameras import Camera
from eetrack.geometry.part_table import (
    TABLE_SIZE,
    contour_point,
    front_depth_at,
    hide_samples,
    occluder_lists,
    part_table,
    point_hidden,
)
from eetrack.geometry.projection import (
    NEAR_M,
    ContourTemplate,
    ProjectedParts,
    contour_points,
    default_template,
    part_ends,
    project_parts,
)
from eetrack.observation.image.chamfer import MIN_VISIBLE, chamfer_errors
from eetrack.observation.image.point_grid import cell_range, pack_points, point_grid
from tests.poses import make_pose

SHAPE = BodyShape()
RADII = SHAPE.radii_array()
SIZE = (240, 180)
MAX_D, EDGE_MAX = 25.0, 6.0
WALK = make_pose(l_shoulder_flexion=30, r_shoulder_flexion=-25, l_elbow_flexion=40,
                 r_elbow_flexion=15, l_hip_flexion=25, r_hip_flexion=-15, l_knee_flexion=10,
                 r_knee_flexion=45, l_shoulder_abduction=12, r_shoulder_abduction=10, root_yaw=15)


# ---------------------------------------------------------------------------- point grid
def grid_point_sets(rng):
    a = rng.integers(-20, 140, size=(300, 2)).astype(float)  # on cell corners too
    a = np.concatenate([a, a[rng.integers(0, 300, 30)]])  # coincident points
    b = np.column_stack([rng.uniform(3.0, 50.0, 40), rng.uniform(-10.0, 5.0, 40)])
    b = np.concatenate([b, np.repeat([[17.25, -2.5]], 15, axis=0)])
    return [a, np.empty((0, 2)), b]


def cells_points(grid, c, box):
    ix0, ix1, iy0, iy1 = cell_range(grid.origin, grid.cells, grid.cell_px, c, *box)
    nx, ny = grid.cells[c]
    if ix0 > ix1 or iy0 > iy1:
        return set()
    assert 0 <= ix0 <= ix1 < nx and 0 <= iy0 <= iy1 < ny
    found = set()
    for iy in range(iy0, iy1 + 1):
        found |= set(grid.order[c, grid.start[c, iy * nx + ix0]:grid.start[c, iy * nx + ix1 + 1]])
    return found


def test_point_grid_is_a_bucketing_of_the_points():
    sets = grid_point_sets(np.random.default_rng(0))
    packed, counts = pack_points(sets)
    assert packed.shape == (3, 330, 2) and counts.tolist() == [330, 0, 55]
    grid = point_grid(sets, 7.5)
    for c, q in enumerate(sets):
        n, (nx, ny) = len(q), grid.cells[c]
        np.testing.assert_array_equal(grid.points[c, :n], q)
        np.testing.assert_array_equal(np.sort(grid.order[c, :n]), np.arange(n))
        start = grid.start[c]
        assert start[0] == 0 and np.all(np.diff(start) >= 0) and np.all(start[nx * ny:] == n)
        for i in range(nx * ny):
            members = q[grid.order[c, start[i]:start[i + 1]]]
            ij = np.floor((members - grid.origin[c]) / 7.5)
            assert np.all(ij[:, 1] * nx + ij[:, 0] == i)


def test_cell_range_finds_every_point_in_a_box():
    rng = np.random.default_rng(1)
    sets = grid_point_sets(rng)
    grid = point_grid(sets, 7.5)
    n_inside = 0
    for _ in range(400):
        c = int(rng.integers(0, 3))
        q = sets[c] if len(sets[c]) else np.zeros((1, 2))
        if rng.random() < 0.4:  # box edges exactly on a point
            p = q[rng.integers(0, len(q))]
            w = rng.choice([0.0, 3.0, 12.0], size=4)
            box = (p[0] - w[0], p[0] + w[1], p[1] - w[2], p[1] + w[3])
        else:
            x0, y0 = rng.uniform(-60.0, 170.0, size=2)
            w, h = rng.uniform(0.0, 50.0, size=2)
            box = (x0, x0 + w, y0, y0 + h)
        found = cells_points(grid, c, box)
        q = sets[c]
        inside = set(np.flatnonzero((q[:, 0] >= box[0]) & (q[:, 0] <= box[1])
                                    & (q[:, 1] >= box[2]) & (q[:, 1] <= box[3])))
        assert inside <= found, (c, box, sorted(inside - found))
        assert all(0 <= m < len(q) for m in found)
        f = q[sorted(found)].reshape(-1, 2)  # only cells that overlap the box
        assert np.all((f[:, 0] >= box[0] - 7.5 - 1e-9) & (f[:, 0] <= box[1] + 7.5 + 1e-9))
        assert np.all((f[:, 1] >= box[2] - 7.5 - 1e-9) & (f[:, 1] <= box[3] + 7.5 + 1e-9))
        n_inside += len(inside)
    assert n_inside > 500  # the boxes do hold points


@pytest.mark.parametrize("box", [(np.nan,) * 4, (np.nan, 50.0, 0.0, 50.0),
                                 (0.0, 50.0, 0.0, np.nan), (1e6, 1e6 + 5, 0.0, 50.0),
                                 (0.0, 50.0, -1e6, -1e6 + 5), (-1e6, -1e6 + 5, -1e6, 1e6)])
def test_cell_range_is_empty_for_nan_or_far_boxes(box):
    grid = point_grid(grid_point_sets(np.random.default_rng(2)), 7.5)
    for c in range(3):
        ix0, ix1, iy0, iy1 = cell_range(grid.origin, grid.cells, grid.cell_px, c, *box)
        assert ix0 > ix1 or iy0 > iy1


@pytest.mark.parametrize("cell_px", [0.0, -1.0, np.nan])
def test_point_grid_rejects_bad_cells(cell_px):
    with pytest.raises(ValueError, match="cell_px"):
        point_grid([np.zeros((3, 2))], cell_px)


# ---------------------------------------------------------------------------- chamfer
def cameras():
    """Three views; the third is zoomed in so that the head and the feet leave the image."""
    return [Camera.look_at(f"c{i}", SIZE, f, [4 * np.cos(a), 4 * np.sin(a), 1.3], [0, 0, 0.9])
            for i, (a, f) in enumerate([(0.2, 200.0), (2.2, 230.0), (4.1, 500.0)])]


def bilinear(D, x, y):
    H, W = D.shape
    x0 = np.clip(np.floor(x).astype(int), 0, W - 2)
    y0 = np.clip(np.floor(y).astype(int), 0, H - 2)
    fx, fy = x - x0, y - y0
    return ((1 - fy) * ((1 - fx) * D[y0, x0] + fx * D[y0, x0 + 1])
            + fy * ((1 - fx) * D[y0 + 1, x0] + fx * D[y0 + 1, x0 + 1]))


def distance_to_segments(q, a, b):
    """(M, K) distances from points q (M, 2) to segments a-b (K, 2)."""
    v = (b - a)[None]
    w = q[:, None] - a[None]
    vv = np.sum(v * v, axis=-1)
    t = np.clip(np.sum(w * v, axis=-1) / np.where(vv > 0, vv, 1.0), 0.0, 1.0)
    return np.linalg.norm(w - t[..., None] * v, axis=-1)


def reference_eps(xy, visible, template, weight, D, edges):
    """eps of one pose in one camera, and the edge distances (None when not seen)."""
    H, W = D.shape
    x, y = xy[:, 0], xy[:, 1]
    keep = (weight[template.part] > 0) & visible & (x >= 0) & (y >= 0) & (x <= W - 1) & (
        y <= H - 1)
    idx = np.flatnonzero(keep)
    if len(idx) < MIN_VISIBLE:
        return 2 * MAX_D, None
    eps = float(np.mean(np.minimum(bilinear(D, x[idx], y[idx]), MAX_D)))
    if len(edges) == 0:
        return eps, None
    firsts, seg = [], []
    for i, k in enumerate(idx):
        if i > 0 and template.follows[k] and idx[i - 1] == k - 1:
            seg.append((idx[i - 1], k))
        else:
            firsts.append(k)
    d = distance_to_segments(edges, xy[firsts], xy[firsts]).min(axis=1)
    if seg:
        a, b = np.array(seg).T
        d = np.minimum(d, distance_to_segments(edges, xy[a], xy[b]).min(axis=1))
    d = np.minimum(d, EDGE_MAX)
    return eps + float(d.mean()), d


def jittered_template(rng):
    t = default_template()
    param = t.param.copy()
    for s in range(len(PART_NAMES)):
        for side in (0, 1):
            sel = (t.part == s) & (t.kind == side)
            n = sel.sum()
            param[sel] += rng.uniform(-0.3, 0.3, n) / n  # still increasing, no longer even
    return ContourTemplate(t.part, t.kind, param)


@pytest.mark.parametrize("case", ["default", "uneven", "parts"])
def test_chamfer_errors_equal_a_brute_force_reference(case):
    rng = np.random.default_rng({"default": 3, "uneven": 4, "parts": 5}[case])
    cams = cameras()
    template = jittered_template(rng) if case == "uneven" else default_template()
    assert template.even_sides == (case != "uneven")
    weight = np.ones(len(PART_NAMES))
    if case == "parts":
        weight[:] = 0.0
        weight[[PART_NAMES.index("l_forearm"), PART_NAMES.index("r_thigh")]] = 1.0
    P = 20
    base = forward_kinematics(WALK, SHAPE)
    joints = base[None] + rng.normal(scale=0.03, size=(P, 15, 3))
    proj = project_parts(joints, RADII, cams)
    assert np.all(proj.depth > NEAR_M)
    xy, visible = contour_points(proj, template)
    assert not visible.all()  # some self-occlusion
    w, h = SIZE
    distance = rng.uniform(0.0, 40.0, size=(3, h, w)).astype(np.float32)
    base_xy, base_vis = contour_points(project_parts(base[None], RADII, cams), template)
    edge_points = []
    for c in range(3):
        near = base_xy[0, c][base_vis[0, c] & (weight[template.part] > 0)]
        near = near[rng.integers(0, len(near), 120)] + rng.normal(scale=5.0, size=(120, 2))
        far = rng.uniform([0, 0], [w - 1, h - 1], size=(30, 2))
        q = np.concatenate([near, far, near[:5]])  # with coincident points
        edge_points.append(np.empty((0, 2)) if case == "parts" and c == 1 else q)

    eps = chamfer_errors(proj, template, distance, edge_points, MAX_D, EDGE_MAX,
                         parts=weight.astype(bool) if case == "parts" else None)
    assert eps.shape == (P, 3)
    ref = np.empty((P, 3))
    dists = []
    for p in range(P):
        for c in range(3):
            ref[p, c], d = reference_eps(xy[p, c], visible[p, c], template, weight,
                                         distance[c].astype(np.float64), edge_points[c])
            if d is not None:
                dists.append(d)
    np.testing.assert_allclose(eps, ref, rtol=0, atol=1e-9)
    d = np.concatenate(dists)
    seen = ref < 2 * MAX_D
    assert seen.sum() >= 30 and np.ptp(ref[seen]) > 0.5  # mostly seen, not a constant
    assert 0.2 < np.mean(d >= EDGE_MAX) < 0.8  # edges both within and beyond the truncation
    if case != "parts":  # the zoomed view cuts parts of the body off
        H, W = h, w
        out = (xy[:, 2, :, 0] < 0) | (xy[:, 2, :, 0] > W - 1) | (xy[:, 2, :, 1] < 0) | (
            xy[:, 2, :, 1] > H - 1)
        assert out.any(axis=1).all()


@pytest.mark.parametrize("case", ["default", "uneven"])
def test_occlusion_preselection_equals_every_part_tested(case):
    """occluder_lists + point_hidden and hide_samples skip only parts that cannot hide."""
    rng = np.random.default_rng(11)
    template = jittered_template(rng) if case == "uneven" else default_template()
    groups, members = template.groups
    cams = cameras()
    P = 60  # big perturbations: limbs crossing the torso and each other
    joints = forward_kinematics(WALK, SHAPE)[None] + rng.normal(scale=0.12, size=(P, 15, 3))
    proj = project_parts(joints, RADII, cams)
    S, N = len(PART_NAMES), template.n_points
    table = np.empty((S, TABLE_SIZE))
    occluders, counts = np.empty((S, S), dtype=np.int64), np.empty(S, dtype=np.int64)
    xyz = np.empty((3, N))
    hidden = np.empty(N, dtype=bool)
    keep = rng.random(N) < 0.9  # samples not kept are never tested
    n_hidden = 0
    for p in range(P):
        for c in range(len(cams)):
            part_table(proj.centres[p, c], proj.radius_px[p, c], proj.depth[p, c], RADII, table)
            occluder_lists(table, np.ones(S), occluders, counts)
            for k in range(N):
                xyz[:, k] = contour_point(table, template.part[k], template.kind[k],
                                          template.param[k], *template.trig[:, k])[:3]
            every = np.array([any(front_depth_at(table, j, *xyz[:2, k]) < xyz[2, k]
                                  for j in range(S) if j != template.part[k])
                              for k in range(N)])
            listed = np.array([point_hidden(table, occluders, counts, template.part[k],
                                            *xyz[:, k]) for k in range(N)])
            hide_samples(table, occluders, counts, template.param, groups, members,
                         template.even_sides, *xyz, keep, hidden)
            np.testing.assert_array_equal(listed, every)
            np.testing.assert_array_equal(hidden, every & keep)
            n_hidden += every.sum()
    assert n_hidden > 0.1 * P * len(cams) * N  # much is hidden: the test can fail


def test_even_sides():
    assert default_template().even_sides
    assert default_template(2.0).even_sides
    assert not jittered_template(np.random.default_rng(6)).even_sides
    t = default_template()
    param = t.param.copy()
    sel = (t.part == 0) & (t.kind == 1)
    param[sel] = param[sel][::-1]  # evenly spaced but decreasing
    assert not ContourTemplate(t.part, t.kind, param).even_sides


# ---------------------------------------------------------------------------- projection
def numpy_project(cam, points):
    """The lens model of eetrack.geometry.cameras in NumPy, in the order its docstring writes."""
    xc = (points[..., 0, None] * cam.R[:, 0] + points[..., 1, None] * cam.R[:, 1]
          + points[..., 2, None] * cam.R[:, 2]) + cam.t
    z = xc[..., 2]
    zsafe = np.where(np.abs(z) < 1e-9, 1e-9, z)
    x, y = xc[..., 0] / zsafe, xc[..., 1] / zsafe
    k1, k2, p1, p2, k3 = cam.dist
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    K = cam.K
    return np.stack([K[0, 0] * xd + K[0, 1] * yd + K[0, 2], K[1, 1] * yd + K[1, 2]], -1), z


def test_project_parts_equals_camera_project():
    rng = np.random.default_rng(7)
    K = np.array([[310.0, 2.5, 121.0], [0.0, 305.0, 88.0], [0.0, 0.0, 1.0]])
    skewed = Camera.look_at("d", SIZE, 300.0, [0.3, 0.05, 1.1], [3.0, 0.4, 1.0],
                            dist=[-0.21, 0.07, 0.002, -0.0015, 0.01])
    skewed = Camera("d", SIZE, K, skewed.dist, skewed.R, skewed.t)
    cams = [Camera.look_at("a", SIZE, 220.0, [4.0, 1.0, 1.3], [0, 0, 0.9]), skewed]
    poses = np.repeat(make_pose(l_shoulder_flexion=90, r_shoulder_flexion=80)[None], 6, axis=0)
    poses[1:, 6:] += rng.normal(scale=0.2, size=(5, N_DOF - 6))
    joints = forward_kinematics(poses, SHAPE)
    proj = project_parts(joints, RADII, cams)
    ends = part_ends(joints, RADII)
    assert np.any(proj.depth[:, 1] < 0) and np.any(proj.depth[:, 1] > NEAR_M)  # both sides
    for c, cam in enumerate(cams):
        pix, z = cam.project(ends, return_depth=True)
        ref_pix, ref_z = numpy_project(cam, ends)  # the compiled camera, bit for bit
        assert np.array_equal(pix, ref_pix) and np.array_equal(z, ref_z)
        assert np.array_equal(proj.centres[:, c], pix)
        assert np.array_equal(proj.depth[:, c], z)
        assert np.array_equal(proj.radius_px[:, c],
                              cam.focal_px * RADII[None] / np.maximum(z, NEAR_M))


# ---------------------------------------------------------------------------- kinematics
def joint_rotation(pose, name):
    """Ry Rx Rz of the angles of one joint rotation (identity for the axes it lacks)."""
    R = np.broadcast_to(np.eye(3), (len(pose), 3, 3))
    for axis, rot in (("y", rot_y), ("x", rot_x), ("z", rot_z)):
        for i, (_, r, a, sign, _, _) in enumerate(DOFS):
            if r == name and a == axis:
                R = R @ rot(sign * pose[:, 6 + i])
    return R


def reference_fk(pose, L):
    def off(base, R, v):
        return base + R @ np.asarray(v, float)

    out = np.empty((len(pose), 15, 3))
    R_root = root_rotation(pose[:, 3:6])
    R_torso = R_root @ joint_rotation(pose, "waist")
    out[:, 0] = pose[:, :3]
    out[:, 1] = off(out[:, 0], R_torso, [0, 0, L["torso"]])
    out[:, 14] = off(out[:, 1], R_torso @ joint_rotation(pose, "neck"), [0, 0, L["head"]])
    for side, lat in (("l", 1.0), ("r", -1.0)):
        sh, el, wr, hip, kn, an = (np.array([2, 3, 4, 8, 9, 10]) + (0 if side == "l" else 3))
        clav = R_torso @ joint_rotation(pose, f"{side}_clavicle")
        out[:, sh] = off(out[:, 1], clav, [0, lat * L[f"{side}_clavicle"], 0])
        upper = R_torso @ joint_rotation(pose, f"{side}_shoulder")
        out[:, el] = off(out[:, sh], upper, [0, 0, -L[f"{side}_upperarm"]])
        fore = upper @ joint_rotation(pose, f"{side}_elbow")
        out[:, wr] = off(out[:, el], fore, [0, 0, -L[f"{side}_forearm"]])
        out[:, hip] = off(out[:, 0], R_root, [0, lat * 0.5 * L["hip_width"], 0])
        thigh = R_root @ joint_rotation(pose, f"{side}_hip")
        out[:, kn] = off(out[:, hip], thigh, [0, 0, -L[f"{side}_thigh"]])
        shin = thigh @ joint_rotation(pose, f"{side}_knee")
        out[:, an] = off(out[:, kn], shin, [0, 0, -L[f"{side}_shin"]])
    return out


def test_forward_kinematics_equals_numpy():
    rng = np.random.default_rng(8)
    lengths = {"hip_width": 0.22, "torso": 0.53, "head": 0.28, "l_clavicle": 0.18,
               "r_clavicle": 0.2, "l_upperarm": 0.31, "r_upperarm": 0.3, "l_forearm": 0.25,
               "r_forearm": 0.27, "l_thigh": 0.45, "r_thigh": 0.44, "l_shin": 0.41,
               "r_shin": 0.43}
    shape = BodyShape(lengths=lengths)
    lo, hi = pose_limits()
    pose = rng.uniform(np.where(np.isfinite(lo), lo, -np.pi),
                       np.where(np.isfinite(hi), hi, np.pi), size=(200, N_DOF))
    pose[:, :3] = rng.uniform(-3.0, 3.0, size=(200, 3))
    joints = forward_kinematics(pose, shape)
    assert joints.shape == (200, 15, 3)
    ref = reference_fk(pose, lengths)
    np.testing.assert_allclose(joints, ref, rtol=0, atol=1e-12)
    single = forward_kinematics(pose[7], shape)
    assert single.shape == (15, 3)
    np.testing.assert_array_equal(single, joints[7])


def test_parallel_forward_kinematics_and_projection_same_bits(two_threads):
    """Many poses or points are computed in chunks in numba's threads: the same bits."""
    from eetrack.geometry import body, cameras

    rng = np.random.default_rng(19)
    lo, hi = pose_limits()
    n = body.PARALLEL_MIN_POSES + 37
    pose = rng.uniform(np.where(np.isfinite(lo), lo, -np.pi),
                       np.where(np.isfinite(hi), hi, np.pi), size=(n, N_DOF))
    joints = forward_kinematics(pose, SHAPE)  # chunked
    one_by_one = np.array([forward_kinematics(p, SHAPE) for p in pose])  # the serial loop
    assert np.array_equal(joints, one_by_one)
    cam = Camera("c", (640, 480), np.array([[600.0, 0, 320], [0, 610.0, 240], [0, 0, 1]]),
                 np.array([-0.2, 0.05, 1e-3, -2e-3, 0.01]), rot_x(0.1) @ rot_y(-0.2),
                 np.array([0.1, -0.2, 4.0]))
    points = rng.normal(0, 1.5, (cameras.PARALLEL_MIN_POINTS + 999, 3))
    points[:5, 2] = -4.0  # behind the camera, and at depth 0
    points[5] = -cam.R.T @ cam.t
    pix, depth = cam.project(points, return_depth=True)  # chunked
    parts = [cam.project(chunk, return_depth=True) for chunk in np.array_split(points, 8)]
    assert np.array_equal(pix, np.concatenate([p for p, _ in parts]))
    assert np.array_equal(depth, np.concatenate([d for _, d in parts]))
    poses = forward_kinematics(pose[:300], SHAPE)  # 300 poses x 20 ends: chunked
    poses[3, 5] = np.nan  # a NaN end gives NaN pixels, depths and radii, as np.maximum does
    proj = project_parts(poses, RADII, [cam, cam])
    for p in (0, 3, 299):
        single = project_parts(poses[p:p + 1], RADII, [cam, cam])  # 20 ends: the serial loop
        for a, b in ((proj.centres, single.centres), (proj.depth, single.depth),
                     (proj.radius_px, single.radius_px)):
            assert np.array_equal(a[p:p + 1], b, equal_nan=True)
    assert np.isnan(proj.radius_px[3]).any() and not np.isnan(proj.radius_px[0]).any()


def test_parallel_chamfer_errors_same_bits(two_threads):
    """Many particles are scored in chunks in numba's threads, few in the calling thread."""
    from eetrack.observation.image import chamfer

    rng = np.random.default_rng(21)
    cams, template = cameras(), default_template()
    n = chamfer.PARALLEL_MIN_SAMPLES // (3 * template.n_points) + 13  # chunked
    joints = forward_kinematics(WALK, SHAPE)[None] + rng.normal(scale=0.03, size=(n, 15, 3))
    proj = project_parts(joints, RADII, cams)
    w, h = SIZE
    distance = rng.uniform(0.0, 40.0, size=(3, h, w)).astype(np.float32)
    edges = [rng.uniform([0, 0], [w - 1, h - 1], size=(60, 2)) for _ in cams]
    together = chamfer_errors(proj, template, distance, edges, MAX_D, EDGE_MAX)
    for p in (0, n // 2, n - 1):  # one particle: the serial path
        one = ProjectedParts(proj.centres[p:p + 1], proj.radius_px[p:p + 1],
                             proj.depth[p:p + 1], proj.radius_m)
        assert np.array_equal(chamfer_errors(one, template, distance, edges, MAX_D, EDGE_MAX),
                              together[p:p + 1])
