"""BVH reading and forward kinematics: hand-computed rotations, round trip, bad files, real data."""

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eetrack.mocap.bvh import BvhError, read_bvh

POS = ("Xposition", "Yposition", "Zposition")


def bvh_text(joints, motion, frame_time=1 / 120, end_sites=None) -> str:
    """A BVH file from ``joints`` = [(name, parent, offset, channels)] in depth-first order.

    ``end_sites`` maps a joint name to the offset of its End Site.
    """
    end_sites = end_sites or {}
    lines = ["HIERARCHY"]

    def emit(i, pad):
        name, parent, offset, channels = joints[i]
        lines.extend([f"{pad}{'ROOT' if parent < 0 else 'JOINT'} {name}", pad + "{",
                      f"{pad}  OFFSET {' '.join(f'{v:.6f}' for v in offset)}",
                      f"{pad}  CHANNELS {len(channels)} {' '.join(channels)}"])
        for k, (_, p, _, _) in enumerate(joints):
            if p == i:
                emit(k, pad + "  ")
        if name in end_sites:
            lines.extend([f"{pad}  End Site", pad + "  {",
                          f"{pad}    OFFSET {' '.join(f'{v:.6f}' for v in end_sites[name])}",
                          pad + "  }"])
        lines.append(pad + "}")

    for i, (_, parent, _, _) in enumerate(joints):
        if parent < 0:
            emit(i, "")
    lines.extend(["MOTION", f"Frames: {len(motion)}", f"Frame Time: {frame_time:.6f}"])
    lines.extend(" ".join(f"{v:.6f}" for v in row) for row in np.atleast_2d(motion))
    return "\n".join(lines) + "\n"


def write_bvh(path: Path, joints, motion, frame_time=1 / 120, end_sites=None) -> Path:
    path.write_text(bvh_text(joints, motion, frame_time, end_sites), encoding="utf-8")
    return path


# A chain: root (6 channels, positions after a rotation) -> A (ZXY) -> B (XYZ) -> end site.
CHAIN = [
    ("root", -1, (0, 0, 0), ("Zrotation", *POS, "Xrotation", "Yrotation")),
    ("A", 0, (0, 1, 0), ("Zrotation", "Xrotation", "Yrotation")),
    ("B", 1, (1, 0, 0), ("Xrotation", "Yrotation", "Zrotation")),
]
CHAIN_END = {"B": (0, 0, 2)}
# motion columns: root Z, x, y, z, X, Y | A Z, X, Y | B X, Y, Z (degrees)


def chain_frame(root_pos=(0, 0, 0), root=(0, 0, 0), a=(0, 0, 0), b=(0, 0, 0)):
    """A motion row from root (Z, X, Y) degrees, A (Z, X, Y) and B (X, Y, Z)."""
    return [root[0], *root_pos, root[1], root[2], *a, *b]


@pytest.fixture
def chain(tmp_path):
    frames = [
        chain_frame(root_pos=(1, 2, 3)),
        chain_frame(root_pos=(1, 2, 3), root=(90, 0, 0)),  # root Zrot 90
        chain_frame(a=(0, 90, 0)),  # A Xrot 90
        chain_frame(a=(90, 90, 0)),  # A: Rz(90) @ Rx(90)
        chain_frame(b=(90, 90, 0)),  # B: Rx(90) @ Ry(90)
        chain_frame(root_pos=(1, 2, 3), root=(0, 90, 0)),  # root Xrot 90
    ]
    return read_bvh(write_bvh(tmp_path / "chain.bvh", CHAIN, np.array(frames), 1 / 120, CHAIN_END))


def test_hierarchy_is_read(chain):
    assert chain.names == ("root", "A", "B", "B_end")
    np.testing.assert_array_equal(chain.parents, [-1, 0, 1, 2])
    np.testing.assert_allclose(chain.offsets, [[0, 0, 0], [0, 1, 0], [1, 0, 0], [0, 0, 2]])
    assert chain.channels[0] == ("Zrotation", *POS, "Xrotation", "Yrotation")
    assert chain.channels[3] == ()
    np.testing.assert_array_equal(chain.channel_starts, [0, 6, 9, 12])
    assert chain.motion.shape == (6, 12)
    assert chain.fps == pytest.approx(120, rel=1e-4)
    assert not chain.motion.flags.writeable


def test_rest_pose_is_the_sum_of_offsets(chain):
    X = chain.world_positions(0)
    assert X.shape == (1, 4, 3)
    np.testing.assert_allclose(X[0], [[1, 2, 3], [1, 3, 3], [2, 3, 3], [2, 3, 5]], atol=1e-9)


def test_root_rotation_about_z_moves_the_children(chain):
    # Rz(90) takes (0, 1, 0) to (-1, 0, 0), (1, 0, 0) to (0, 1, 0) and leaves z.
    X = chain.world_positions(1)[0]
    np.testing.assert_allclose(X, [[1, 2, 3], [0, 2, 3], [0, 3, 3], [0, 3, 5]], atol=1e-6)


def test_joint_rotation_moves_only_its_descendants(chain):
    # A: Rx(90): B's offset (1, 0, 0) stays, the end site's (0, 0, 2) becomes (0, -2, 0).
    X = chain.world_positions(2)[0]
    np.testing.assert_allclose(X, [[0, 0, 0], [0, 1, 0], [1, 1, 0], [1, -1, 0]], atol=1e-6)


def test_rotation_order_is_the_channel_order_zxy(chain):
    # A lists Z then X: R = Rz(90) @ Rx(90); (0, 0, 2) -> Rz(90) (0, -2, 0) = (2, 0, 0)
    # (the other order would give (0, -2, 0)).
    X = chain.world_positions(3)[0]
    np.testing.assert_allclose(X[2], [0, 2, 0], atol=1e-6)
    np.testing.assert_allclose(X[3], [2, 2, 0], atol=1e-6)


def test_rotation_order_is_the_channel_order_xyz(chain):
    # B lists X then Y: R = Rx(90) @ Ry(90); (0, 0, 2) -> Rx(90) (2, 0, 0) = (2, 0, 0)
    # (Ry(90) @ Rx(90) would give (0, -2, 0)).
    X = chain.world_positions(4)[0]
    np.testing.assert_allclose(X[3], [3, 1, 0], atol=1e-6)


def test_six_channel_root_translates_and_rotates(chain):
    # root at (1, 2, 3), Rx(90): A's offset (0, 1, 0) -> (0, 0, 1).
    X = chain.world_positions(5)[0]
    np.testing.assert_allclose(X[:2], [[1, 2, 3], [1, 2, 4]], atol=1e-6)


def test_frame_selection_matches_all_frames(chain):
    everything = chain.world_positions()
    assert everything.shape == (6, 4, 3)
    np.testing.assert_allclose(chain.world_positions([4, 1]), everything[[4, 1]])
    np.testing.assert_allclose(chain.world_positions(slice(2, 4)), everything[2:4])


def test_position_channels_add_to_the_offset_or_replace_it(tmp_path):
    joints = [("hips", -1, (0, 100, 0), POS), ("knee", 0, (0, -50, 0), ())]
    path = write_bvh(tmp_path / "offset.bvh", joints, np.array([[1.0, -2.0, 3.0]]))
    np.testing.assert_allclose(read_bvh(path).world_positions()[0, 0], [1, 98, 3])
    replaced = read_bvh(path, translation="replace").world_positions()[0]
    np.testing.assert_allclose(replaced, [[1, -2, 3], [1, -52, 3]])
    with pytest.raises(ValueError, match="translation"):
        read_bvh(path, translation="absolute")


def random_tree(rng):
    """A branching skeleton, depth-first, with random channel orders and offsets."""
    rotations = ["Xrotation", "Yrotation", "Zrotation"]
    joints = [("hips", -1, rng.normal(size=3), (*POS, *rng.permutation(rotations)))]
    for name, parent in (("spine", 0), ("head", 1), ("l_arm", 1), ("l_hand", 3), ("leg", 0)):
        joints.append((name, parent, rng.normal(size=3), tuple(rng.permutation(rotations))))
    return joints


def reference_positions(joints, end_sites, motion):
    """World positions by a per-frame loop with scipy's intrinsic Euler angles."""
    out = []
    for row in motion:
        col, R, x = 0, [], []
        for _, parent, offset, channels in joints:
            values = dict(zip(channels, row[col:col + len(channels)], strict=True))
            col += len(channels)
            rot = [c for c in channels if c.endswith("rotation")]
            local = Rotation.from_euler("".join(c[0] for c in rot),
                                        [values[c] for c in rot], degrees=True).as_matrix()
            t = np.asarray(offset, dtype=float) + [values.get(p, 0.0) for p in POS]
            R.append(local if parent < 0 else R[parent] @ local)
            x.append(t if parent < 0 else x[parent] + R[parent] @ t)
        for name, offset in end_sites.items():
            j = [n for n, *_ in joints].index(name)
            x.append(x[j] + R[j] @ np.asarray(offset))
        out.append(x)
    return np.array(out)


def test_round_trip_against_a_reference_implementation(tmp_path):
    rng = np.random.default_rng(0)
    joints = random_tree(rng)
    end_sites = {"head": (0.0, 0.3, 0.0), "l_hand": (0.2, 0.0, 0.0)}
    n_channels = sum(len(c) for *_, c in joints)
    motion = np.round(rng.uniform(-180, 180, size=(7, n_channels)), 6)
    bvh = read_bvh(write_bvh(tmp_path / "tree.bvh", joints, motion, 1 / 30, end_sites))
    # end sites come right after their parent joint, depth-first
    assert bvh.names == ("hips", "spine", "head", "head_end", "l_arm", "l_hand", "l_hand_end",
                         "leg")
    np.testing.assert_array_equal(bvh.parents, [-1, 0, 1, 2, 1, 4, 5, 0])
    assert np.all(bvh.parents[1:] < np.arange(1, 8))
    assert bvh.channels[0] == joints[0][3] and bvh.channels[7] == joints[5][3]
    np.testing.assert_allclose(bvh.motion, motion)
    np.testing.assert_allclose(bvh.offsets[[0, 1, 2, 4, 5, 7]],
                               [np.round(o, 6) for _, _, o, _ in joints], atol=1e-9)
    assert bvh.frame_time == pytest.approx(1 / 30, abs=1e-6)
    rounded = [(n, p, np.round(o, 6), c) for n, p, o, c in joints]
    expected = reference_positions(rounded, end_sites, motion)
    order = [0, 1, 2, 4, 5, 7, 3, 6]  # reference: the joints, then the end sites
    np.testing.assert_allclose(bvh.world_positions()[:, order], expected, atol=1e-9)


def test_names_with_spaces_and_braces_on_the_name_line(tmp_path):
    text = ("HIERARCHY\nROOT Bip01 Pelvis {\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition "
            "Zposition\n JOINT Bip01 L Thigh {\n  OFFSET 0 -1 0\n  CHANNELS 0\n }\n}\n"
            "MOTION\nFrames: 1\nFrame Time: 0.01\n1 2 3\n")
    path = tmp_path / "spaces.bvh"
    path.write_text(text)
    bvh = read_bvh(path)
    assert bvh.names == ("Bip01 Pelvis", "Bip01 L Thigh")
    np.testing.assert_allclose(bvh.world_positions()[0, 1], [1, 1, 3])


# ---------------------------------------------------------------------------- bad files
@pytest.fixture
def good_text():
    motion = np.zeros((3, 12))
    return bvh_text(CHAIN, motion, 1 / 120, CHAIN_END)


def _edit_line(text, index, new):
    lines = text.splitlines()
    lines[index] = new
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("edit, problem, line", [
    (lambda t: t.rsplit("\n", 2)[0] + "\n", r"truncated motion block: Frames: declares 3", None),
    (lambda t: _edit_line(t, -1, "0 " * 11), r"11 values, but the HIERARCHY has 12 channels "
                                             r"\(short line\)", "last"),
    (lambda t: _edit_line(t, -2, "0 " * 13), r"13 values, but the HIERARCHY has 12", "last-1"),
    (lambda t: t + "0 " * 12 + "\n", r"1 more frame lines than the 3 that Frames: declares",
     "last"),
    (lambda t: _edit_line(t, -1, "0 0 0 abc" + " 0" * 8), r"value 4, 'abc', is not a finite",
     "last"),
    (lambda t: _edit_line(t, -1, "0 0 nan" + " 0" * 9), r"value 3, 'nan'", "last"),
    (lambda t: t.replace("Xrotation Yrotation Zrotation", "Xrotation Yrot Zrotation"),
     r"unknown channel name 'Yrot'", None),
    (lambda t: t.replace("MOTION\n", ""), r"no MOTION section", None),
    (lambda t: t.replace("Frames: 3", "Frames: three"), r"'three' is not a frame count", None),
    (lambda t: t.replace("Frame Time: 0.008333", "Frame Time: 0"), r"not a positive number",
     None),
    (lambda t: t.replace("OFFSET 0.000000 1.000000", "OFFSET 0.000000 x1"), r"'x1' is not a "
                                                                            "number", None),
    (lambda t: t.replace("CHANNELS 3 Zrotation", "CHANNELS 7 Zrotation"),
     r"CHANNELS count '7'", None),
    (lambda t: t.replace("HIERARCHY\n", ""), r"expected 'HIERARCHY'", None),
    (lambda t: t.replace("JOINT B", "JOINT A"), r"duplicate joint name 'A'", None),
    (lambda t: t.replace("  }\n}\nMOTION", "MOTION"), r"expected '}' closing joint", None),
])
def test_bad_files_raise_bvh_error_naming_file_line_and_problem(tmp_path, good_text, edit,
                                                                problem, line):
    text = edit(good_text)
    assert text != good_text
    path = tmp_path / "bad.bvh"
    path.write_text(text)
    with pytest.raises(BvhError, match=problem) as info:
        read_bvh(path)
    message = str(info.value)
    assert message.startswith(f"{path}, line ")
    if line is not None:
        n_lines = len(text.splitlines())
        assert f"line {n_lines - (line == 'last-1')}:" in message


def test_bvh_error_is_a_value_error():
    assert issubclass(BvhError, ValueError)


# ---------------------------------------------------------------------------- real data
def _cmu_walks(shared_data):
    folder = shared_data / "mocap" / "cmu-walks"
    files = sorted(folder.glob("*.bvh"))
    if not files:
        pytest.skip(f"no BVH files in {folder}")
    return files


def test_real_files_load_with_rigid_bones(shared_data):
    for path in _cmu_walks(shared_data):
        bvh = read_bvh(path)
        assert bvh.fps == pytest.approx(60, rel=1e-3), path
        assert bvh.motion.shape == (bvh.n_frames, sum(len(c) for c in bvh.channels))
        X = bvh.world_positions()
        assert X.shape == (bvh.n_frames, len(bvh.names), 3) and np.all(np.isfinite(X))
        bones = np.linalg.norm(X[:, 1:] - X[:, bvh.parents[1:]], axis=-1)
        rest = np.linalg.norm(bvh.offsets[1:], axis=-1)
        # a joint without position channels stays at its offset's distance from its parent
        rigid = [not any(c.endswith("position") for c in ch) for ch in bvh.channels[1:]]
        assert sum(rigid) == len(bvh.names) - 1, path
        np.testing.assert_allclose(bones[:, rigid], np.broadcast_to(rest[rigid], bones.shape),
                                   atol=1e-6)
