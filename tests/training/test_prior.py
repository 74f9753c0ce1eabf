"""Training the motion prior (eqs. 6-8) from mocap: CMU walks, procedural gaits, retargeting."""

import numpy as np
import pytest

from eetrack.geometry.body import BodyShape
from eetrack.motion.prior import load_prior
from eetrack.training.prior import procedural_prior, read_body_file, train_prior

#: K = 6 on the shared CMU walks explains 97.3 % of the variance (measured); the bound leaves room
CMU_EXPLAINED_MIN = 0.95


def test_explained_variance_on_cmu_walks(shared_data, tmp_path):
    files = sorted((shared_data / "mocap" / "cmu-walks").glob("*.bvh"))
    prior, report = train_prior(files, tmp_path / "cmu.npz", components=6)
    print(f"CMU walks, K = 6: {100 * prior.explained_variance_total:.2f} % explained")
    assert prior.K == 6 and prior.fps == 60.0
    assert prior.explained_variance_total > CMU_EXPLAINED_MIN
    assert f"{100 * prior.explained_variance_total:.2f} %" in report
    # the T-pose frame leading six of the files is cut off, not learned as a 2 m jump
    assert report.count("1 of") == 6
    forward, left, up = np.sqrt(np.diag(prior.sigma_r))
    assert forward < 0.05  # no jump: walking at 1-2 m/s is 17-37 mm per frame
    # the walking speed (~22 mm/frame) is in Sigma_r, along the heading, not subtracted as a mean
    assert forward > 0.015 and forward > 3 * left and forward > 3 * up
    assert load_prior(tmp_path / "cmu.npz").sources == tuple(str(f) for f in files)


# ---------------------------------------------------------------------------- training
def test_procedural_prior_is_deterministic():
    shape = BodyShape()
    a = procedural_prior(shape, 60.0, seeds=range(100, 103), n_frames=200)
    b = procedural_prior(shape, 60.0, seeds=range(100, 103), n_frames=200)
    np.testing.assert_array_equal(a.components, b.components)
    np.testing.assert_array_equal(a.sigma_y, b.sigma_y)
    assert a.K == 6 and a.n_frames == 600 and a.explained_variance_total > 0.9
    assert a.sources[0] == "procedural gait, seed 100"
    assert a.body_lengths == shape.lengths


def test_read_body_file(tmp_path):
    path = tmp_path / "body.toml"
    path.write_text("[body]\nstature_m = 1.6\n[body.lengths]\ntorso = 0.45\n"
                    "[body.radii]\nhead = [0.07, 0.1]\n")
    shape = read_body_file(path)
    reference = BodyShape()
    assert shape.lengths["torso"] == 0.45
    assert shape.lengths["l_shin"] == pytest.approx(reference.lengths["l_shin"] * 1.6
                                                    / reference.stature_m)
    assert shape.radii["head"] == (0.07, 0.1)
    path.write_text("[body]\nheight = 1.6\n")
    with pytest.raises(ValueError, match=r"body\.toml.*height"):
        read_body_file(path)
    path.write_text("[body.lengths]\ntorso = -1\n")
    with pytest.raises(ValueError, match="positive"):
        read_body_file(path)


def test_train_prior_retargets_to_the_given_body(shared_data, tmp_path):
    path = tmp_path / "body.toml"
    path.write_text("[body]\nstature_m = 1.6\n")
    files = sorted((shared_data / "mocap" / "cmu-walks").glob("002_*.bvh"))
    prior, report = train_prior(files, tmp_path / "p.npz", components=4, fps=30.0, body=path)
    assert prior.K == 4 and prior.fps == 30.0
    assert prior.body_lengths == read_body_file(path).lengths
    assert "stature 1.60 m" in report and "r  (mm/frame" in report
    with pytest.raises(ValueError, match="neither"):
        train_prior(files, tmp_path / "q.npz", body=tmp_path / "nothing")
