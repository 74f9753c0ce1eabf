"""Tests of image features: edges, distance transforms, median background, gating, cache."""

import os
import sys
import threading

import cv2
import numba
import numpy as np
import pytest
from scipy import ndimage

from eetrack.io.person_masks import PersonMasks
from eetrack.observation.image.features import (
    FeatureConfig,
    FeatureExtractor,
    _colour_change,
    distance_map,
    edge_map,
    median_uint8,
)


@pytest.mark.parametrize("density", [0.001, 0.02, 0.2])
def test_distance_map_equals_scipy_edt(density):
    rng = np.random.default_rng(0)
    edges = rng.random((90, 120)) < density
    edges[5, 7] = True
    for max_d in (5.0, 25.0, 1000.0):
        d = distance_map(edges, max_d)
        assert d.dtype == np.float32 and d.shape == edges.shape
        ref = np.minimum(ndimage.distance_transform_edt(~edges), max_d)
        np.testing.assert_allclose(d, ref, atol=0.01)
        assert np.all(d[edges] == 0)


def test_distance_map_without_edges_is_the_truncation():
    d = distance_map(np.zeros((10, 12), bool), 17.0)
    assert d.dtype == np.float32
    np.testing.assert_array_equal(d, 17.0)


def ring(mask):
    """Pixels of ``mask`` with a 4-neighbour outside it."""
    return mask & ~ndimage.binary_erosion(mask, border_value=0)


def test_edge_map_finds_a_bright_rectangle():
    img = np.full((80, 120), 30, np.uint8)
    rect = np.zeros(img.shape, bool)
    rect[20:60, 30:90] = True
    img[rect] = 200
    cfg = FeatureConfig()
    for image in (img, cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)):
        edges = edge_map(image, cfg)
        assert edges.dtype == np.bool_ and edges.shape == img.shape
        boundary = ring(rect) | ring(~rect)  # the pixels on either side of the step
        # every edge lies within 1 px of the step, every step pixel has an edge within 2 px
        assert ndimage.distance_transform_edt(~boundary)[edges].max() <= 1.0
        assert ndimage.distance_transform_edt(~edges)[ring(rect)].max() <= 2.0
        assert not edges[25:55, 35:85].any() and not edges[:15].any()


def test_edge_map_finds_an_isoluminant_colour_boundary():
    """Two colours with the same grey level: the channels still see the boundary."""
    img = np.zeros((60, 80, 3), np.uint8)
    img[:, :40] = (200, 100, 0)  # BGR, grey 81.5
    img[:, 40:] = (0, 100, 68)  # grey 79.0
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    cfg = FeatureConfig()
    assert not edge_map(grey, cfg).any()
    edges = edge_map(img, cfg)
    cols = np.nonzero(edges.any(axis=0))[0]
    assert set(cols) <= {38, 39, 40, 41}
    assert edges[5:55, 38:42].any(axis=1).all()


class FakeSequence:
    """Two cameras, a static background and a white square moving right by 6 px per frame."""

    def __init__(self, n_frames=20, size=(160, 64), square=12, step=6):
        self.cameras = ["cam0", "cam1"]
        self.n_frames = n_frames
        self.square, self.step = square, step
        w, h = size
        xs = np.arange(w)
        bg = np.empty((2, h, w, 3), np.uint8)
        for c in range(2):
            bg[c, ..., 0] = (40 + xs / 4 + 10 * c).astype(np.uint8)[None]
            bg[c, ..., 1] = 50
            bg[c, ..., 2] = 60 - 10 * c
            bg[c, 4:24, 8:40] = (200, 190, 180)  # a static bright box: background clutter
        self.background = bg
        self.calls = 0

    def square_mask(self, t):
        h, w = self.background.shape[1:3]
        mask = np.zeros((h, w), bool)
        x0 = 4 + self.step * t
        mask[36:36 + self.square, x0:x0 + self.square] = True
        return mask

    def image(self, t, c):
        self.calls += 1
        img = self.background[c].copy()
        img[self.square_mask(t)] = 255
        return img

    def sample(self, frames, c):
        return [self.image(int(t), c) for t in frames]


def test_median_background_recovers_the_static_scene():
    seq = FakeSequence()
    # every pixel is covered in at most 2 of the 20 frames
    cover = np.sum([seq.square_mask(t) for t in range(seq.n_frames)], axis=0)
    assert 0 < cover.max() <= 2 < seq.n_frames / 2
    ex = FeatureExtractor(seq, FeatureConfig(foreground="median", background_frames=40))
    assert len(ex.background) == 2
    assert all(b.shape == (64, 160, 3) and b.dtype == np.uint8 for b in ex.background)
    np.testing.assert_array_equal(np.stack(ex.background), seq.background)
    assert ex.use_foreground


@pytest.mark.parametrize("n", [1, 2, 3, 8, 40, 41])
def test_median_uint8_equals_numpy_median(n):
    """Odd and even frame counts, ties, the extremes 0 and 255, a two-valued split."""
    rng = np.random.default_rng(n)
    stack = rng.integers(0, 256, (n, 23, 19, 3), dtype=np.uint8)
    stack[:, 0] = 255
    stack[:, 1] = 0
    stack[: n // 2, 2], stack[n // 2:, 2] = 0, 255  # even n: the mean of 0 and 255, floored
    stack[:, 3] = rng.integers(100, 103, (n, 19, 3))  # many ties
    expected = np.median(stack, axis=0).astype(np.uint8)
    got = median_uint8(stack)
    assert got.dtype == np.uint8 and got.shape == (23, 19, 3)
    np.testing.assert_array_equal(got, expected)
    if n % 2 == 0:
        assert got[2, 0, 0] == 127


def test_median_uint8_rejects_other_stacks():
    with pytest.raises(ValueError, match="uint8 stack"):
        median_uint8(np.zeros((3, 4, 4, 3), dtype=np.float32))
    with pytest.raises(ValueError, match="uint8 stack"):
        median_uint8(np.zeros((0, 4, 4, 3), dtype=np.uint8))


@pytest.mark.parametrize("threshold", [30.0, 29.99999, 30.000001, 17.3, 0.0])
def test_colour_change_equals_the_numpy_formula(threshold):
    """The compiled colour distance test has the bits of the NumPy one, near the threshold."""
    rng = np.random.default_rng(int(threshold * 10))
    image = rng.integers(40, 216, (60, 80, 3)).astype(np.uint8)
    step = np.round(rng.normal(scale=threshold / 1.7 + 0.5, size=image.shape))
    background = (image + step).clip(0, 255).astype(np.uint8)
    diff = image.astype(np.int16) - background.astype(np.int16)
    dist = np.sqrt(np.sum(diff.astype(np.float32) ** 2, axis=-1))
    expected = dist > threshold
    got = _colour_change(image, background, np.float32(threshold))
    assert got.dtype == np.uint8
    np.testing.assert_array_equal(got > 0, expected)
    if threshold > 0:
        assert 0.1 < expected.mean() < 0.9 and np.any(np.abs(dist - threshold) < 1.0)


def test_foreground_mask_marks_the_square():
    seq = FakeSequence()
    ex = FeatureExtractor(seq, FeatureConfig(foreground="median"))
    for t in (0, 7, 13):
        for c in range(2):
            square = seq.square_mask(t)
            fg = ex.foreground_mask(t, c, seq.image(t, c))
            iou = (fg & square).sum() / (fg | square).sum()
            assert iou > 0.9
            assert fg[ndimage.binary_erosion(square, iterations=2)].all()
            assert not fg[~ndimage.binary_dilation(square, iterations=2)].any()


def test_edges_away_from_the_foreground_are_removed():
    seq = FakeSequence()
    cfg = FeatureConfig(foreground="median", foreground_margin_px=4)
    gated = FeatureExtractor(seq, cfg)(10)
    plain = FeatureExtractor(seq, FeatureConfig(foreground="none"))(10)
    square = seq.square_mask(10)
    box = np.zeros_like(square)
    box[4:24, 8:40] = True
    near_box = ndimage.binary_dilation(ring(box) | ring(~box), iterations=2)
    near_square = ndimage.binary_dilation(ring(square), iterations=2)
    assert plain.foreground is None
    assert gated.foreground.shape == (2, 64, 160)
    for c in range(2):
        # the static box has edges without gating, none with it
        assert plain.edges[c][near_box].sum() > 50
        assert not gated.edges[c][near_box].any()
        # the moving square keeps its outline
        assert gated.edges[c][near_square].sum() > 30
        assert ndimage.distance_transform_edt(~gated.edges[c])[ring(square)].max() <= 2.0
        # gated edges all lie within the dilated foreground
        reach = ndimage.binary_dilation(gated.foreground[c], iterations=4 + 1)
        assert not gated.edges[c][~reach].any()
        # D^I is the truncated distance transform of the gated edges
        np.testing.assert_allclose(gated.distance[c],
                                   distance_map(gated.edges[c], cfg.max_distance_px), atol=1e-5)


def test_feature_cache():
    seq = FakeSequence()
    ex = FeatureExtractor(seq, FeatureConfig(foreground="auto", cache_frames=3))
    first = ex(5)
    calls = seq.calls
    assert ex(5) is first
    assert seq.calls == calls  # no image read again
    for t in (6, 7, 8):
        ex(t)
    again = ex(5)  # evicted (least recently used), recomputed with equal content
    assert again is not first
    np.testing.assert_array_equal(again.edges, first.edges)
    # least-recently-used, not first-in: touching 7 keeps it
    ex(7)
    seven = ex(7)
    ex(9)
    assert ex(7) is seven
    # a start frame where the foreground does not fit switches it off: the cache is cleared
    nowhere = np.zeros((64, 160), bool)
    nowhere[50:60, 140:150] = True
    assert ex.choose_foreground(7, [nowhere, nowhere]) is None and not ex.use_foreground
    off = ex(7)
    assert off is not seven and off.foreground is None
    assert off.edges.sum() > seven.edges.sum()


def _same_features(a, b):
    for name in ("edges", "distance", "outline", "foreground"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_prefetched_features_equal_computed_ones(two_threads):
    seq = FakeSequence()
    cfg = FeatureConfig(foreground="median")
    reference = FeatureExtractor(seq, cfg)
    with FeatureExtractor(seq, cfg) as ex:
        ex.prefetch(6)
        assert 6 in ex._pending
        main = threading.get_ident()
        readers, nice = set(), set()
        image = seq.image

        def read(t, c):
            readers.add(threading.get_ident())
            if hasattr(os, "getpriority"):
                nice.add(os.getpriority(os.PRIO_PROCESS, threading.get_native_id()))
            return image(t, c)

        seq.image = read
        ex.prefetch(7)  # read in the background thread, at the lowest priority (Linux)
        feats = ex(7)
        assert readers and main not in readers
        if sys.platform == "linux":
            assert nice == {19}
        seq.image = image
        _same_features(feats, reference(7))
        _same_features(ex(6), reference(6))
        np.testing.assert_array_equal(ex.image(7, 1), reference.image(7, 1))
        assert not ex._pending
    assert ex._background is None  # the thread ended with the block


def test_prefetch_errors_reach_the_frame_that_needs_them(two_threads):
    seq = FakeSequence()
    image = seq.image

    def broken(t, c):
        if t == 4:
            raise OSError("frame 4 of cam1 is corrupt")
        return image(t, c)

    seq.image = broken
    with FeatureExtractor(seq, FeatureConfig(foreground="none")) as ex:
        ex.prefetch(4)
        ex.prefetch(5)
        assert ex(3).edges.shape == (2, 64, 160)  # other frames are not affected
        with pytest.raises(OSError, match="frame 4"):
            ex(4)
        ex(5)
        ex.prefetch(4)  # an unused failed prefetch is dropped at close
    assert ex._background is None and not ex._pending


def test_no_prefetch_with_one_thread_or_outside_the_sequence():
    seq = FakeSequence(n_frames=5)
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        with FeatureExtractor(seq, FeatureConfig(foreground="none")) as ex:
            ex.prefetch(2)
            assert not ex._pending and ex._background is None
    finally:
        numba.set_num_threads(before)
    if numba.config.NUMBA_NUM_THREADS >= 2:
        numba.set_num_threads(2)
        try:
            with FeatureExtractor(seq, FeatureConfig(foreground="none")) as ex:
                ex.prefetch(5)
                ex.prefetch(-1)
                assert not ex._pending
        finally:
            numba.set_num_threads(before)


def test_foreground_usable():
    seq = FakeSequence()
    ex = FeatureExtractor(seq, FeatureConfig(foreground="auto"))
    model_on_square = [seq.square_mask(3)] * 2
    assert ex.foreground_usable(3, model_on_square, "median")
    static = np.zeros((64, 160), bool)
    static[50:60, 140:150] = True  # a "subject" where nothing moves
    assert not ex.foreground_usable(3, [static, static], "median")
    assert not ex.foreground_usable(3, [np.zeros((64, 160), bool)] * 2, "median")


def test_no_background_when_foreground_is_none():
    seq = FakeSequence()
    ex = FeatureExtractor(seq, FeatureConfig(foreground="none"))
    assert ex.background is None and not ex.use_foreground
    assert seq.calls == 0  # no frames read for a background
    assert ex.choose_foreground(3, [seq.square_mask(3)] * 2) is None  # nothing to gate with


def test_feature_config_rejects_unknown_foreground_mode():
    with pytest.raises(ValueError, match="foreground"):
        FeatureConfig(foreground="mog2")


# ------------------------------------------------------------------ the detector's person masks
class MaskedSequence(FakeSequence):
    """FakeSequence with person masks: the square (dilated by 1 px), absent in ``missing``."""

    def __init__(self, missing=(), **kwargs):
        super().__init__(**kwargs)
        h, w = self.background.shape[1:3]
        masks = np.stack([[cv2.dilate(self.square_mask(t).astype(np.uint8), np.ones((3, 3)))
                           > 0] * 2 for t in range(self.n_frames)])
        present = np.ones((self.n_frames, 2), bool)
        for t, c in missing:
            present[t, c], masks[t, c] = False, False
        self.person_masks = PersonMasks.from_masks(masks, present, [(w, h)] * 2,
                                                   ["cam0", "cam1"])


def test_mask_foreground_is_the_detectors_mask_and_reads_no_background():
    seq = MaskedSequence()
    ex = FeatureExtractor(seq, FeatureConfig(foreground="mask"))
    assert seq.calls == 0 and ex.background is None and ex.source == "mask"
    feats = ex(7)
    np.testing.assert_array_equal(feats.foreground[0], seq.person_masks.mask(7, 0, (160, 64)))
    # edges far from the person (the static bright box) are gated away, the square's are kept
    assert not feats.edges[0, 4:24, 8:40].any() and feats.edges[0].any()
    near = cv2.dilate(seq.person_masks.mask(7, 0, (160, 64)).astype(np.uint8),
                      np.ones((11, 11), np.uint8)) > 0
    assert not (feats.edges[0] & ~near).any()


def test_an_image_without_a_mask_takes_its_cameras_nearest_mask():
    seq = MaskedSequence(missing=[(5, 1), (6, 1), (7, 1)])
    ex = FeatureExtractor(seq, FeatureConfig(foreground="mask"))
    image = seq.image(6, 1)
    for t, nearest in ((5, 4), (6, 5 - 1), (7, 8)):
        expected = seq.person_masks.mask(nearest, 1, (160, 64))
        np.testing.assert_array_equal(ex.foreground_mask(t, 1, image), expected, err_msg=str(t))
    np.testing.assert_array_equal(ex.foreground_mask(6, 0, image),
                                  seq.person_masks.mask(6, 0, (160, 64)))


def test_auto_takes_the_masks_first_then_the_median():
    moving = MaskedSequence()
    ex = FeatureExtractor(moving, FeatureConfig(foreground="auto"))
    assert ex.choose_foreground(3, [moving.square_mask(3)] * 2) == "mask"
    elsewhere = MaskedSequence()  # masks of someone else: not usable, the median is
    elsewhere.person_masks = MaskedSequence(step=-1).person_masks
    ex = FeatureExtractor(elsewhere, FeatureConfig(foreground="auto"))
    assert not ex.foreground_usable(12, [elsewhere.square_mask(12)] * 2, "mask")
    assert ex.choose_foreground(12, [elsewhere.square_mask(12)] * 2) == "median"
    unmasked = FakeSequence()
    ex = FeatureExtractor(unmasked, FeatureConfig(foreground="auto"))
    assert ex.choose_foreground(3, [unmasked.square_mask(3)] * 2) == "median"
    still = MaskedSequence(step=0)  # the square never moves: the median background holds it
    ex = FeatureExtractor(still, FeatureConfig(foreground="auto"))
    assert not ex.foreground_usable(3, [still.square_mask(3)] * 2, "median")
    assert ex.choose_foreground(3, [still.square_mask(3)] * 2) == "mask"
    assert ex(3).foreground[0][still.square_mask(3)].all()
    plain = FakeSequence(step=0)  # no masks: no foreground at all, as before
    ex = FeatureExtractor(plain, FeatureConfig(foreground="auto"))
    assert ex.choose_foreground(3, [plain.square_mask(3)] * 2) is None


def test_mask_foreground_without_masks_is_refused():
    with pytest.raises(ValueError, match=r"has no masks\.npz"):
        FeatureExtractor(FakeSequence(), FeatureConfig(foreground="mask"))
