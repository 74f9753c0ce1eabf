"""The ``ee`` configuration: three sections in Python, one flat ``[endeffectors]`` table in TOML."""

import dataclasses

import pytest

from eetrack.config.configfile import ConfigError, load_config, save_config, to_dict
from eetrack.inference.endeffector_config import (
    EndEffectorConfig,
    LimbCouplingConfig,
    LimbFilterConfig,
    LimbObservationConfig,
)
from eetrack.inference.tracker import TrackConfig

#: a configuration file of before the sections: every key of the table, flat
OLD_FILE = """\
method = "ee"

[endeffectors]
particles = 30
layers = 2
survival = 0.4
resample = "multinomial"
noise_scale = 1.5
alpha_a = 0.25
appearance_max = 50.0
contour_density = 1.5
max_distance_px = 12.0
edge_max_distance_px = 8.0
edge_points = 20
band_px = 10.0
swap_margin_m = 0.02
reseed_fraction = 0.25
kinematic_sigma_p_m = 0.05
kinematic_sigma_dir_rad = 0.2
full_views = 1.5
kinematic_gate = 3.0
fuse = false
fusion_sigma_pose_m = 0.1
fusion_gate = 2.5
trust_radius_m = 0.2
trust_angle_rad = 0.7
keypoints = false
"""


def test_every_key_has_one_section_and_the_24_keys_are_those_of_the_flat_table():
    keys = [f.name for s in (LimbFilterConfig, LimbObservationConfig, LimbCouplingConfig)
            for f in dataclasses.fields(s)]
    assert len(keys) == len(set(keys)) == 24
    assert sorted(to_dict(EndEffectorConfig())) == sorted(keys)


def test_an_old_configuration_file_loads_into_the_sections(tmp_path):
    path = tmp_path / "old.toml"
    path.write_text(OLD_FILE)
    limbs = load_config(TrackConfig, path).endeffectors
    assert limbs.filters == LimbFilterConfig(30, 2, 0.4, "multinomial", 1.5, 0.25, 0.02, 0.2, 0.7)
    assert limbs.observation == LimbObservationConfig(0.25, 50.0, 1.5, 12.0, 8.0, 20, 10.0, False)
    assert limbs.coupling == LimbCouplingConfig(0.05, 0.2, 1.5, 3.0, False, 0.1, 2.5)


def test_a_saved_configuration_keeps_the_flat_keys_and_reads_back_the_same(tmp_path):
    path = tmp_path / "old.toml"
    path.write_text(OLD_FILE)
    config = load_config(TrackConfig, path)
    save_config(config, tmp_path / "saved.toml")
    text = (tmp_path / "saved.toml").read_text()
    assert "[endeffectors]\n" in text and "[endeffectors." not in text
    assert load_config(TrackConfig, tmp_path / "saved.toml") == config


def test_flat_keys_build_the_sections_and_bad_keys_or_values_are_named(tmp_path):
    config = EndEffectorConfig.flat(particles=20, fuse=False, band_px=9.0)
    assert (config.filters.particles, config.coupling.fuse, config.observation.band_px) == (
        20, False, 9.0)
    assert config.filters.layers == LimbFilterConfig().layers  # the rest default
    with pytest.raises(TypeError, match="particels"):
        EndEffectorConfig.flat(particels=20)
    with pytest.raises(ConfigError, match=r"particels.*\[endeffectors\]"):
        load_config(TrackConfig, None, {"endeffectors": {"particels": 20}})
    with pytest.raises(ConfigError, match=r"\[endeffectors\].*alpha_a"):
        load_config(TrackConfig, None, {"endeffectors": {"alpha_a": 2.0}})
