"""Tests of configuration loading: nested dataclasses, strict keys and types, TOML round trip."""

import dataclasses
import tomllib

import pytest

from eetrack.config.configfile import ConfigError, from_dict, load_config, save_config, to_dict
from eetrack.inference.tracker import TrackConfig
from eetrack.motion.random_walk import RandomWalkConfig
from eetrack.observation.image.chamfer import ChamferConfig
from eetrack.observation.image.features import FeatureConfig


def test_from_dict_fills_nested_dataclasses_and_keeps_defaults():
    cfg = from_dict(TrackConfig, {"method": "pf", "particles": 123,
                                  "features": {"canny_low": 12.5, "foreground": "none"},
                                  "dynamics": {"knee_rad": 0.1}})
    assert isinstance(cfg, TrackConfig)
    assert cfg.method == "pf" and cfg.particles == 123
    assert isinstance(cfg.features, FeatureConfig)
    assert cfg.features.canny_low == 12.5 and cfg.features.foreground == "none"
    assert cfg.features.canny_high == FeatureConfig().canny_high  # default kept
    assert cfg.dynamics == dataclasses.replace(RandomWalkConfig(), knee_rad=0.1)
    assert cfg.chamfer == ChamferConfig()
    assert cfg.layers == TrackConfig().layers
    assert from_dict(TrackConfig, {}) == TrackConfig()


def test_int_is_accepted_for_a_float_field():
    cfg = from_dict(TrackConfig, {"survival": 1, "chamfer": {"sigma_z_px": 4}})
    assert cfg.survival == 1.0 and isinstance(cfg.survival, float)
    assert isinstance(cfg.chamfer.sigma_z_px, float)


@pytest.mark.parametrize(
    ("values", "key", "section"),
    [
        ({"partciles": 10}, "partciles", "the top level"),
        ({"features": {"canny": 3}}, "canny", "[features]"),
        ({"chamfer": {"sigma": 3}}, "sigma", "[chamfer]"),
    ],
)
def test_unknown_keys_raise_naming_key_and_section(values, key, section):
    with pytest.raises(ConfigError) as info:
        from_dict(TrackConfig, values)
    message = str(info.value)
    assert repr(key) in message and section in message


@pytest.mark.parametrize(
    ("values", "name"),
    [
        ({"particles": "many"}, "particles"),
        ({"particles": 2.5}, "particles"),
        ({"particles": True}, "particles"),  # a bool is not an int here
        ({"survival": "half"}, "survival"),
        ({"survival": False}, "survival"),
        ({"method": 3}, "method"),
        ({"features": 3}, "features"),
        ({"features": {"max_distance_px": [1, 2]}}, "max_distance_px"),
    ],
)
def test_wrong_types_raise(values, name):
    with pytest.raises(ConfigError, match=name):
        from_dict(TrackConfig, values)


@pytest.mark.parametrize(
    ("values", "match"),
    [
        ({"method": "kalman"}, "method"),
        ({"features": {"foreground": "mog"}}, "foreground"),
        ({"layers": 0}, "layers"),
    ],
)
def test_invalid_values_raise_config_error(values, match):
    with pytest.raises(ConfigError, match=match):
        from_dict(TrackConfig, values)


def test_optional_fields():
    @dataclasses.dataclass(frozen=True)
    class WithOptional:
        scale: float | None = None
        label: str = "x"

    assert from_dict(WithOptional, {"scale": 2.0}).scale == 2.0
    assert from_dict(WithOptional, {}).scale is None


def test_save_and_load_round_trip(tmp_path):
    cfg = TrackConfig(method="pf", particles=777, layers=3, survival=0.35, seed=42,
                      resample="multinomial",
                      features=FeatureConfig(blur_sigma_px=0.0, canny_low=11.0,
                                             foreground="median", cache_frames=2),
                      chamfer=ChamferConfig(sigma_z_px=2.25, edge_points=50, band_px=9.5),
                      dynamics=RandomWalkConfig(root_position_m=0.02, knee_rad=0.123456789))
    path = tmp_path / "config.toml"
    save_config(cfg, path)
    text = path.read_text()
    assert tomllib.loads(text)["features"]["canny_low"] == 11.0
    loaded = load_config(TrackConfig, path)
    assert loaded == cfg
    assert to_dict(loaded) == to_dict(cfg)
    # defaults round-trip too
    save_config(TrackConfig(), path)
    assert load_config(TrackConfig, path) == TrackConfig()


def test_load_config_overrides(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('method = "pf"\n[features]\ncanny_low = 5.0\ncanny_high = 60.0\n')
    cfg = load_config(TrackConfig, path, overrides={"seed": 9, "features": {"canny_high": 70.0}})
    assert cfg.method == "pf" and cfg.seed == 9
    assert cfg.features.canny_low == 5.0 and cfg.features.canny_high == 70.0
    assert load_config(TrackConfig) == TrackConfig()
    assert load_config(TrackConfig, overrides={"layers": 2}).layers == 2


def test_load_config_errors_name_the_file(tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(ConfigError, match=r"nope\.toml"):
        load_config(TrackConfig, missing)
    bad = tmp_path / "bad.toml"
    bad.write_text("method = \n")
    with pytest.raises(ConfigError, match=r"bad\.toml"):
        load_config(TrackConfig, bad)
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("[features]\nsigma = 1.0\n")
    with pytest.raises(ConfigError, match=r"unknown\.toml.*sigma.*\[features\]"):
        load_config(TrackConfig, unknown)


def test_contour_density_is_the_methods_unless_set():
    from eetrack.geometry.projection import default_template
    from eetrack.inference.methods import DEFAULT_CONTOUR_DENSITY

    assert TrackConfig(method="ee").contour_density == DEFAULT_CONTOUR_DENSITY["ee"] == 0.5
    assert TrackConfig(method="apf").contour_density == TrackConfig(method="pf").contour_density
    assert TrackConfig(method="apf").contour_density == 1.0
    own = ChamferConfig(contour_density=1.5)
    assert TrackConfig(method="ee", chamfer=own).contour_density == 1.5
    assert default_template(0.5).n_points < 0.6 * default_template(1.0).n_points
    with pytest.raises(ValueError, match="contour_density"):
        ChamferConfig(contour_density=-1.0)
