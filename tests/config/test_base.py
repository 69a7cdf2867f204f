from dataclasses import dataclass, field

import pytest

from adafuse.config import config_to_dict, load_config, merge_config
from adafuse.errors import ConfigError


@dataclass(frozen=True)
class Inner:
    lr: float = 1e-3
    steps: tuple[int, ...] = (10, 20)


@dataclass(frozen=True)
class Outer:
    name: str = "x"
    seed: int = 0
    inner: Inner = field(default_factory=Inner)


def test_merge_nested_and_types():
    cfg = merge_config(Outer(), {"seed": 3, "inner": {"lr": 1, "steps": [5]}})
    assert cfg.seed == 3 and cfg.inner.lr == 1.0 and isinstance(cfg.inner.lr, float)
    assert cfg.inner.steps == (5,)
    assert Outer().inner.steps == (10, 20)  # defaults untouched


def test_unknown_key_is_named():
    with pytest.raises(ConfigError, match=r"inner.*unknown key.*'lrr'"):
        merge_config(Outer(), {"inner": {"lrr": 1}})


def test_wrong_type_is_named():
    with pytest.raises(ConfigError, match="seed"):
        merge_config(Outer(), {"seed": "three"})


def test_load_toml_and_yaml_roundtrip(tmp_path):
    (tmp_path / "a.toml").write_text('seed = 7\n[inner]\nlr = 0.5\n')
    (tmp_path / "b.yaml").write_text("seed: 7\ninner:\n  lr: 0.5\n")
    a = load_config(tmp_path / "a.toml", Outer)
    b = load_config(tmp_path / "b.yaml", Outer)
    assert a == b and a.seed == 7 and a.inner.lr == 0.5
    assert merge_config(Outer(), config_to_dict(a)) == a


def test_unreadable_and_malformed_files_name_the_file(tmp_path):
    with pytest.raises(ConfigError, match="missing.toml"):
        load_config(tmp_path / "missing.toml", Outer)
    (tmp_path / "bad.toml").write_text("seed = = 1")
    with pytest.raises(ConfigError, match="bad.toml.*TOML"):
        load_config(tmp_path / "bad.toml", Outer)
