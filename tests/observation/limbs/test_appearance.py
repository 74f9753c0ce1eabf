"""Tests of limb patches, eigen-templates, the appearance energy and its training."""

import cv2
import numpy as np
import pytest

from eetrack.geometry.body import PART_NAMES
from eetrack.geometry.limbs import (
    LIMB_NAMES,
    LIMB_PARENT_INDEX,
    LIMB_PART_INDEX,
    LIMB_TYPE_OF,
    LIMB_TYPES,
)
from eetrack.geometry.projection import project_parts, visible_fraction
from eetrack.io.sequence import SequenceFolder, body_shape_for
from eetrack.observation.limbs import patches as patches_module
from eetrack.observation.limbs.appearance import (
    AppearanceError,
    AppearanceModel,
    fit_eigen_template,
    grey_image,
    limb_patches,
    load_appearance,
    save_appearance,
)
from eetrack.synthetic.sequences import synthesize
from eetrack.training import appearance as training_appearance
from eetrack.training.appearance import collect_patches, save_eigen_figure, train_appearance

SIZE = (32, 16)
MARGIN = 1.2


def unit(x: np.ndarray) -> np.ndarray:
    """Zero mean, unit norm along the last axis."""
    x = x - x.mean(axis=-1, keepdims=True)
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def smooth_step(x):
    return 0.5 * (1 + np.tanh(x / 1.4))


def bar_profile(along, across, length, half_width):
    """Grey level of a bar in its own frame: brighter proximal half and a brighter right side."""
    inside = (smooth_step(half_width - np.abs(across)) * smooth_step(along)
              * smooth_step(length - along))
    level = 120 + 80 * smooth_step(length / 2 - along) + 40 * smooth_step(across)
    return 30 + inside * (level - 30)


def bar_image(proximal, angle, length=60.0, half_width=6.0, size=(200, 200)):
    """A (H, W) float image of the bar with its proximal end at ``proximal``, axis at ``angle``."""
    u = np.array([np.cos(angle), np.sin(angle)])
    n = np.array([u[1], -u[0]])
    yy, xx = np.mgrid[:size[1], :size[0]].astype(float)
    d = np.stack([xx - proximal[0], yy - proximal[1]], axis=-1)
    return bar_profile(d @ u, d @ n, length, half_width), proximal + length * u


# -------------------------------------------------------------------------------------- patches
def test_patch_of_a_bar_is_canonical_at_every_angle():
    length, half_width = 60.0, 6.0
    h, w = SIZE
    along = (np.arange(h) + 0.5) / h * length
    across = (2 * (np.arange(w) + 0.5) / w - 1) * MARGIN * half_width
    expected = unit(bar_profile(along[:, None], across[None, :], length, half_width).ravel())
    start = np.array([97.3, 101.6])  # sub-pixel proximal end
    patches = []
    for angle_deg in (90, 0, 33, 135, 200, 290):  # 90: drawn downwards, the canonical pose
        image, distal = bar_image(start, np.deg2rad(angle_deg))
        patches.append(limb_patches(image, start[None], distal[None], np.array([half_width]),
                                    SIZE, MARGIN)[0])
    patches = np.array(patches)
    np.testing.assert_allclose(np.linalg.norm(patches, axis=1), 1.0, rtol=1e-5)
    np.testing.assert_allclose(patches.mean(axis=1), 0.0, atol=1e-6)
    # every angle gives the canonical bar: vertical, proximal (brighter) half at the top,
    # the bar's right side (brighter stripe) on the patch's right
    assert np.abs(patches - expected).max() < 0.01
    assert np.abs(patches - patches[0]).max() < 0.01
    grid = patches[0].reshape(SIZE)
    assert grid[:, 6:10].mean() > grid[:, [0, 15]].mean()  # bar in the middle columns
    assert grid[2:14, 4:12].mean() > grid[18:30, 4:12].mean()  # brighter top half
    assert grid[:, 8:12].mean() > grid[:, 4:8].mean()  # bright stripe on the right


def test_patch_is_invariant_to_brightness_and_contrast():
    image, distal = bar_image(np.array([60.0, 50.0]), 0.7)
    args = (np.array([[60.0, 50.0]]), distal[None], np.array([6.0]))
    np.testing.assert_allclose(limb_patches(2.5 * image + 40, *args),
                               limb_patches(image, *args), atol=1e-5)


@pytest.fixture
def texture():
    """A smooth random BGR image of 120 x 90 pixels."""
    rng = np.random.default_rng(3)
    small = rng.integers(0, 256, (12, 16, 3), dtype=np.uint8)
    return cv2.resize(small, (120, 90), interpolation=cv2.INTER_CUBIC)


def test_batched_patches_equal_one_at_a_time(texture, monkeypatch):
    rng = np.random.default_rng(0)
    N = 23
    proximal = rng.uniform([-10, -10], [130, 100], (N, 2))
    distal = proximal + rng.normal(0, 25, (N, 2))
    radius = rng.uniform(1, 8, N)
    distal[4] = proximal[4]  # a limb seen end-on: any orientation, but a patch
    monkeypatch.setattr(patches_module, "_REMAP_MAX_ROWS", 7)  # several remap chunks
    batched, inside = limb_patches(texture, proximal, distal, radius, return_inside=True)
    assert batched.shape == (N, SIZE[0] * SIZE[1]) and batched.dtype == np.float32
    single = np.concatenate([limb_patches(texture, proximal[i:i + 1], distal[i:i + 1],
                                          radius[i:i + 1]) for i in range(N)])
    np.testing.assert_allclose(batched, single, atol=1e-6)
    grey = grey_image(texture)
    np.testing.assert_allclose(limb_patches(grey, proximal, distal, radius), batched, atol=1e-6)
    assert np.all((inside >= 0) & (inside <= 1))
    assert np.isfinite(batched).all()


def test_inside_fraction_and_bad_limbs(texture):
    proximal = np.array([[60.0, 20.0], [60.0, 70.0], [np.nan, 3.0]])
    distal = np.array([[60.0, 60.0], [60.0, 110.0], [10.0, 3.0]])  # 2nd: half below the image
    patches, inside = limb_patches(texture, proximal, distal, np.array([5.0, 5.0, 5.0]),
                                   return_inside=True)
    assert inside[0] == 1.0
    assert 0.4 < inside[1] < 0.6
    assert inside[2] == 0.0 and not patches[2].any()
    # out-of-image samples read the edge row: the patch's bottom rows repeat
    rows = patches[1].reshape(SIZE)
    np.testing.assert_allclose(rows[-1], rows[-4], atol=1e-6)
    with pytest.raises(ValueError, match="shape"):
        limb_patches(texture, proximal[:, :1], distal, np.ones(3))
    with pytest.raises(ValueError, match="radius_px"):
        limb_patches(texture, proximal, distal, np.ones(2))
    with pytest.raises(ValueError, match="image"):
        limb_patches(np.zeros((4, 4, 4)), proximal, distal, np.ones(3))


# ------------------------------------------------------------------------------ eigen-templates
def bar_patches(rng, n):
    """Patches of bars of varied width, brightness and placement, with pixel noise."""
    out = []
    for _ in range(n):
        start = rng.uniform(60, 80, 2)
        angle = rng.uniform(0, 2 * np.pi)
        image, distal = bar_image(start, angle, length=rng.uniform(40, 60),
                                  half_width=rng.uniform(4, 7), size=(140, 140))
        image = image * rng.uniform(0.6, 1.4) + rng.normal(0, 3, image.shape)
        jitter = rng.normal(0, 0.7, (2, 2))
        out.append(limb_patches(image, (start + jitter[0])[None], (distal + jitter[1])[None],
                                np.array([6.0]))[0])
    return np.array(out)


def test_training_patches_lie_near_feature_space_random_ones_far():
    rng = np.random.default_rng(1)
    train = bar_patches(rng, 40)
    template = fit_eigen_template(train, "forearm", SIZE, components=15)
    assert template.K == 15 and template.n_training == 40
    D = template.D
    _, dffs_train = template.distances(train)
    _, dffs_new = template.distances(bar_patches(rng, 10))
    _, dffs_random = template.distances(unit(rng.normal(size=(10, D)).astype(np.float32)))
    # rho is the mean of the D - K discarded eigenvalues: training residuals average to
    # (D - K) (N - 1) / N of it
    np.testing.assert_allclose(dffs_train.mean(), (D - 15) * 39 / 40, rtol=1e-3)
    assert np.median(dffs_new) / D < 5  # measured 3.2
    assert dffs_random.min() > 100 * np.median(dffs_new)  # measured 330
    assert dffs_random.min() > 10 * dffs_new.max()  # measured 240
    assert np.all(template.energy(train) < template.energy(unit(rng.normal(size=(1, D))))[0])


def test_difs_and_dffs_match_a_hand_computation():
    rng = np.random.default_rng(2)
    size, K, N = (6, 4), 5, 400
    D = size[0] * size[1]
    basis = np.linalg.qr(rng.normal(size=(D, D)))[0]
    spectrum = np.r_[[9.0, 5.0, 3.0, 2.0, 1.5], np.full(D - K, 0.2)]
    mu = rng.normal(size=D)

    def draw(n):
        return mu + (rng.normal(size=(n, D)) * np.sqrt(spectrum)) @ basis.T

    x = draw(N)
    template = fit_eigen_template(x, "shin", size, components=K)
    # by hand: eigen-decomposition of the sample covariance
    m = x.mean(axis=0)
    values, vectors = np.linalg.eigh(np.cov(x.T))
    values, vectors = values[::-1], vectors[:, ::-1]
    rho = values[K:].mean()
    z = draw(7)
    y = (z - m) @ vectors[:, :K]
    difs = (y**2 / values[:K]).sum(axis=1)
    dffs = (((z - m) ** 2).sum(axis=1) - (y**2).sum(axis=1)) / rho
    np.testing.assert_allclose(template.eigenvalues, values[:K], rtol=1e-8)
    np.testing.assert_allclose(template.rho, rho, rtol=1e-8)
    np.testing.assert_allclose(np.abs(template.project(z)), np.abs(y), rtol=1e-4, atol=1e-4)
    got_difs, got_dffs = template.distances(z)
    np.testing.assert_allclose(got_difs, difs, rtol=1e-4)
    np.testing.assert_allclose(got_dffs, dffs, rtol=1e-4)
    np.testing.assert_allclose(template.energy(z), (difs + dffs) / D, rtol=1e-4)
    # the normalisation: samples of the model score 1 on average
    assert 0.9 < template.energy(draw(4000)).mean() < 1.15


def test_fit_limits_and_errors():
    rng = np.random.default_rng(4)
    x = unit(rng.normal(size=(5, 512)))
    assert fit_eigen_template(x, "forearm", SIZE, components=15).K == 3  # N - 2
    with pytest.raises(ValueError, match="at least 3"):
        fit_eigen_template(x[:2], "forearm", SIZE)
    with pytest.raises(ValueError, match="shape"):
        fit_eigen_template(x[:, :100], "forearm", SIZE)
    with pytest.raises(ValueError, match="limb type"):
        fit_eigen_template(x, "thigh", SIZE)
    x[0, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        fit_eigen_template(x, "forearm", SIZE)
    template = fit_eigen_template(x[1:], "shin", SIZE)
    with pytest.raises(ValueError, match=r"\(N, 512\)"):
        template.energy(x[:, :64])


# ---------------------------------------------------------------------------------- the model
@pytest.fixture
def model():
    rng = np.random.default_rng(5)
    return AppearanceModel(
        {t: fit_eigen_template(bar_patches(rng, 12), t, SIZE, components=6) for t in LIMB_TYPES},
        sequences=("a/seq",), sources={t: np.arange(48).reshape(12, 4) for t in LIMB_TYPES})


def test_save_load_round_trip(model, tmp_path):
    path = save_appearance(model, tmp_path / "sub" / "appearance.npz")
    loaded = load_appearance(path)
    assert list(loaded) == list(LIMB_TYPES) and len(loaded) == 2
    assert loaded.sequences == ("a/seq",)
    probe = bar_patches(np.random.default_rng(6), 3)
    for t in LIMB_TYPES:
        a, b = model[t], loaded[t]
        assert (b.limb_type, b.size, b.K, b.n_training, b.margin, b.rho) == (
            a.limb_type, a.size, a.K, a.n_training, a.margin, a.rho)
        for name in ("mean", "components", "eigenvalues"):
            np.testing.assert_array_equal(getattr(b, name), getattr(a, name))
        np.testing.assert_array_equal(loaded.sources[t], model.sources[t])
        np.testing.assert_array_equal(b.energy(probe), a.energy(probe))
    with pytest.raises(KeyError, match="thigh"):
        loaded["thigh"]


def test_load_rejects_bad_files(model, tmp_path):
    with pytest.raises(AppearanceError, match="no such"):
        load_appearance(tmp_path / "missing.npz")
    text = tmp_path / "text.npz"
    text.write_text("not a zip")
    with pytest.raises(AppearanceError, match="not a readable"):
        load_appearance(text)
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(AppearanceError, match="no metadata"):
        load_appearance(tmp_path / "other.npz")
    path = save_appearance(model, tmp_path / "good.npz")
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    del arrays["shin__components"]
    np.savez(tmp_path / "cut.npz", **arrays)
    with pytest.raises(AppearanceError, match="shin__components"):
        load_appearance(tmp_path / "cut.npz")
    arrays["metadata"] = np.array('{"format": "eetrack-motion-prior", "version": 1}')
    np.savez(tmp_path / "prior.npz", **arrays)
    with pytest.raises(AppearanceError, match="format"):
        load_appearance(tmp_path / "prior.npz")


def test_eigen_figure(model, tmp_path):
    image = cv2.imread(str(save_eigen_figure(model, tmp_path / "fig3.png")))
    fewer = cv2.imread(str(save_eigen_figure(model, tmp_path / "fewer.png", n_components=2)))
    assert image is not None and image.std() > 10
    assert fewer.shape[1] < image.shape[1]  # one column per component


def test_spread_order():
    order = training_appearance._spread_order(20)
    assert sorted(order) == list(range(20))
    assert list(order[:4]) == [0, 16, 8, 4]
    first = np.sort(training_appearance._spread_order(1000)[:8])
    assert np.diff(first).min() >= 100


# --------------------------------------------------------------------- training on a sequence
@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    """A rendered 30-frame walk (3 cameras, 320 x 240) and a model trained on frames 0-19."""
    root = tmp_path_factory.mktemp("appearance")
    path = synthesize(root / "walk", n_frames=30, n_cameras=3, seed=11, size=(320, 240))
    model, report = train_appearance([path], root / "appearance.npz", frames=range(20),
                                     n_patches=40)
    return path, root / "appearance.npz", model, report


def test_train_appearance(walk, tmp_path):
    path, out, model, report = walk
    loaded = load_appearance(out)
    assert loaded.sequences == (str(path),)
    for t in LIMB_TYPES:
        assert model[t].n_training == 40 and model[t].K == 15
        src = model.sources[t]
        assert src.shape == (40, 4)
        assert np.all(src[:, 0] == 0) and np.all(src[:, 1] < 20)
        of_type = {n for n, k in zip(LIMB_NAMES, LIMB_TYPE_OF, strict=True) if k == t}
        assert set(PART_NAMES[s] for s in src[:, 3]) <= of_type
        assert np.ptp(src[:, 1]) >= 10  # frames spread over the candidates
        assert f"{t}: 40 patches" in report
        np.testing.assert_array_equal(loaded.sources[t], src)
    two, _ = train_appearance([path, path], tmp_path / "two.npz", frames=range(20), n_patches=9)
    for t in LIMB_TYPES:
        assert np.bincount(two.sources[t][:, 0]).tolist() == [5, 4]
    with pytest.raises(AppearanceError, match="visibility"):
        train_appearance([path], tmp_path / "none.npz", frames=range(2), visibility_min=1.01)


def test_collected_patches_are_the_visible_limbs(walk):
    path = walk[0]
    with SequenceFolder.open(path) as seq:
        shape = body_shape_for(seq, seq.groundtruth.joints)
        everything, where = collect_patches(seq, [3], shape, visibility_min=0.0,
                                            return_sources=True)
        strict = collect_patches(seq, [3], shape)
    for t in LIMB_TYPES:
        assert len(everything[t]) == 2 * 3  # both limbs in the 3 cameras
        assert set(map(tuple, where[t][:, :2])) == {(3, 0), (3, 1), (3, 2)}
        assert len(strict[t]) <= len(everything[t])
    assert sum(len(v) for v in strict.values()) < 12  # some limbs are occluded


def rotate(v, angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def test_true_limb_scores_lower_energy_than_displaced(walk):
    """Issue 4: a patch at the true limb state beats sideways shifts and rotations."""
    path, _, model, _ = walk
    displaced_higher, energies = [], []
    with SequenceFolder.open(path) as seq:
        gt = seq.groundtruth
        shape = body_shape_for(seq, gt.joints)
        for t in range(20, 30, 3):
            proj = project_parts(gt.joints[t][None], shape.radii_array(), seq.cameras)
            for c, cam in enumerate(seq.cameras):
                grey = grey_image(seq.image(t, c))
                for s, parent, limb_type in zip(LIMB_PART_INDEX, LIMB_PARENT_INDEX,
                                                LIMB_TYPE_OF, strict=True):
                    if visible_fraction(proj, c, s, parent, cam.size) < 0.8:
                        continue
                    p0, p1 = proj.centres[0, c, s]
                    axis = p1 - p0
                    n = np.array([axis[1], -axis[0]]) / np.linalg.norm(axis)
                    shifts = [sign * d * n for d in (5, 10, 20) for sign in (1, -1)]
                    turns = [np.deg2rad(sign * a) for a in (20, 30, 40) for sign in (1, -1)]
                    proximal = [p0] + [p0 + v for v in shifts] + [p0] * len(turns)
                    distal = ([p1] + [p1 + v for v in shifts]
                              + [p0 + rotate(axis, a) for a in turns])
                    template = model[limb_type]
                    e = template.energy(template.patches(
                        grey, np.array(proximal), np.array(distal),
                        np.full(len(proximal), proj.radius_px[0, c, s].max())))
                    displaced_higher.append(e[1:] > e[0])
                    energies.append(e)
    displaced_higher, energies = np.array(displaced_higher), np.array(energies)
    assert len(energies) >= 20
    assert displaced_higher.mean() > 0.95  # measured 0.99
    assert displaced_higher.sum(axis=1).min() >= 10  # of 12 displaced states, in every case
    assert np.median(energies[:, 0]) < 10  # measured 3.5
    ratio = energies[:, 1:].min(axis=1) / energies[:, 0]
    assert np.median(ratio) > 3  # measured 6


def test_train_appearance_command(small_sequence, tmp_path, capsys):
    from eetrack.cli import main

    out = tmp_path / "appearance.npz"
    assert main(["train-appearance", str(small_sequence), "--out", str(out), "--frames", "0:20",
                 "--patches", "12", "--components", "5"]) == 0
    assert "forearm" in capsys.readouterr().out
    model = load_appearance(out)
    assert set(model) == {"forearm", "shin"}
    assert all(model[k].components.shape[1] <= 5 for k in model)
    assert out.with_suffix(".png").stat().st_size > 1000
    assert main(["train-appearance", str(tmp_path / "none"), "--out", str(out)]) == 2
