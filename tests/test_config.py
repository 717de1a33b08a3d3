"""Config overrides: defaults are the truth; unknown keys and wrong types are errors."""

import pytest

from pyvslam.config import VOConfig, load_yaml, override, parse_key_values
from pyvslam.errors import ConfigError


def test_nested_and_dotted_overrides_agree():
    a = override(VOConfig(), {"features": {"n_features": 1234}})
    b = override(VOConfig(), {"features.n_features": "1234"})
    assert a == b
    assert a.features.n_features == 1234
    assert a.tracking == VOConfig().tracking


def test_unknown_key_names_the_key_and_the_allowed_ones():
    with pytest.raises(ConfigError, match=r"features\.n_featurs.*n_features"):
        override(VOConfig(), {"features.n_featurs": 5})
    with pytest.raises(ConfigError, match="unknown config key 'bogus'"):
        override(VOConfig(), {"bogus": {}})


def test_wrong_type_is_an_error():
    with pytest.raises(ConfigError, match="expects int"):
        override(VOConfig(), {"features.n_features": "many"})
    with pytest.raises(ConfigError, match="is a section"):
        override(VOConfig(), {"features": 3})


def test_a_choice_outside_its_list_is_an_error():
    cfg = override(VOConfig(), {"init.general_model": "fundamental"})
    assert cfg.init.general_model == "fundamental"
    with pytest.raises(ConfigError, match="init.general_model.*'essential', 'fundamental'.*'homography'"):
        override(VOConfig(), {"init.general_model": "homography"})


def test_yaml_file(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("features:\n  n_features: 800\n")
    assert override(VOConfig(), load_yaml(p)).features.n_features == 800
    p.write_text("- a\n- b\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_yaml(p)
    with pytest.raises(ConfigError, match="not found"):
        load_yaml(tmp_path / "missing.yaml")


def test_key_values():
    assert parse_key_values(["a=1", "b = x=y"]) == {"a": "1", "b": "x=y"}
    with pytest.raises(ConfigError, match="key=value"):
        parse_key_values(["novalue"])
