"""The person masks file: a bit-exact round trip, scaling to the image, a corrupt file named."""

import numpy as np
import pytest

from eetrack.io.person_masks import MASKS_FILE, MaskError, PersonMasks, load_masks, save_masks


# ---------------------------------------------------------------------------- person masks
def random_masks(rng, T=4, C=2, size=(40, 30)):
    w, h = size
    masks = rng.random((T, C, h, w)) < 0.3
    present = rng.random((T, C)) < 0.8
    return PersonMasks.from_masks(masks * present[..., None, None], present,
                                  [(4 * w, 4 * h)] * C, ["a", "b"]), masks


def test_masks_round_trip_bit_for_bit_and_scale_to_the_image(tmp_path):
    masks, raw = random_masks(np.random.default_rng(0))
    back = load_masks(save_masks(tmp_path / MASKS_FILE, masks))
    assert np.array_equal(back.bits, masks.bits) and np.array_equal(back.present, masks.present)
    assert back.camera_names == ("a", "b") and back.image_sizes == ((160, 120),) * 2
    t, c = np.argwhere(masks.present)[0]
    assert np.array_equal(back.stored(t, c), raw[t, c])
    big = back.mask(t, c, (160, 120))
    assert big.shape == (120, 160)
    # each stored pixel is a 4x4 block of the image (inside the blocks, away from their edges)
    assert np.array_equal(big[1::4, 1::4], raw[t, c])
    t, c = np.argwhere(~masks.present)[0]
    assert back.mask(t, c, (160, 120)) is None


@pytest.mark.parametrize(("damage", "message"), [
    (lambda p: p.write_bytes(p.read_bytes()[:100]), "not a readable .npz"),
    (lambda p: p.write_bytes(b""), "the file is empty"),
    (lambda p: np.savez(str(p), bits=np.zeros((1, 2, 3, 4), np.uint8)), "missing array(s)"),
])
def test_a_corrupt_mask_file_is_named_in_one_line(damage, message, tmp_path):
    path = save_masks(tmp_path / MASKS_FILE, random_masks(np.random.default_rng(1))[0])
    damage(path)
    with pytest.raises(MaskError, match=r"masks\.npz") as caught:
        load_masks(path)
    assert message in str(caught.value) and "\n" not in str(caught.value)
