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


# ---- strict types and declared ranges (issue 13) -------------------------------------------------------------------

import dataclasses  # noqa: E402

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from adafuse.config.base import Checked, check_fields, limit  # noqa: E402
from adafuse.config.backbone import BackboneConfig  # noqa: E402
from adafuse.config.data import GenerateConfig, RigConfig  # noqa: E402
from adafuse.config.fusion import FusionConfig  # noqa: E402
from adafuse.config.infer import FilterConfig, InferConfig  # noqa: E402
from adafuse.config.train import EvalConfig, FusionTrainConfig  # noqa: E402


@dataclass(frozen=True)
class Ranged(Checked):
    rate: float = limit(1.0, gt=0)
    count: int = limit(2, ge=1, le=10)
    kind: str = limit("a", choices=("a", "b"))
    sizes: tuple[int, int] = limit((4, 4), ge=1)
    fps: float | None = limit(None, gt=0)


def _one_line(e) -> str:
    assert "\n" not in str(e.value) and len(str(e.value)) < 400, str(e.value)
    return str(e.value)


@pytest.mark.parametrize("changes, match", [
    ({"rate": 0.0}, r"Ranged.rate must be > 0, got 0.0"),
    ({"count": 11}, r"Ranged.count must be <= 10"),
    ({"count": 0}, r"Ranged.count must be >= 1"),
    ({"kind": "c"}, r"Ranged.kind must be one of \['a', 'b'\]"),
    ({"sizes": (4, 0)}, r"Ranged.sizes must be >= 1, got \(4, 0\)"),
    ({"fps": -30.0}, r"Ranged.fps must be > 0"),
    ({"rate": "2.0"}, r"Ranged.rate: expected float, got '2.0'"),
    ({"count": True}, r"Ranged.count: expected int"),
    ({"count": 2.5}, r"Ranged.count: expected int"),
    ({"sizes": (4,)}, r"Ranged.sizes: expected"),
])
def test_ranges_and_types_checked_when_built(changes, match):
    with pytest.raises(ConfigError, match=match) as e:
        Ranged(**changes)
    _one_line(e)
    with pytest.raises(ConfigError, match=match):
        dataclasses.replace(Ranged(), **changes)
    assert Ranged(fps=None).fps is None and Ranged(count=10, rate=1).rate == 1


def test_string_in_a_float_field_is_refused_from_a_file(tmp_path):
    """``radius = "2.0"`` passed the type check, went into index.json, then the folder refused the fixed config."""
    (tmp_path / "rig.toml").write_text('[rig]\nradius = "2.0"\n')
    with pytest.raises(ConfigError, match=r"rig.radius: expected a number, got '2.0'") as e:
        load_config(tmp_path / "rig.toml", GenerateConfig)
    _one_line(e)


@pytest.mark.parametrize("cls, text, match", [
    (GenerateConfig, "[rig]\nradius = 0\n", "RigConfig.radius must be > 0"),
    (GenerateConfig, "sequence_length = -4\n", "GenerateConfig.sequence_length must be >= 1"),
    (GenerateConfig, "frames = 0\n", "GenerateConfig.frames must be >= 1"),
    (GenerateConfig, "fps = [25.0, 10.0]\n", "min <= max"),
    (GenerateConfig, "[rig]\nfov_deg = 180\n", "fov_deg must be < 180"),
    (GenerateConfig, "[scene]\nn_between = [3, 2]\n", "n_between must be \\(min, max\\)"),
    (GenerateConfig, 'body = "stick"\n', "body must be one of"),
    (InferConfig, "batch_size = -1\n", "InferConfig.batch_size must be >= 1"),
    (InferConfig, "batch_size = 0\n", "InferConfig.batch_size must be >= 1"),
    (InferConfig, "fps = -30\n", "InferConfig.fps must be > 0"),
    (InferConfig, "min_confidence = 1.5\n", "min_confidence must be <= 1"),
    (InferConfig, "frames = [10, 2]\n", "first <= last"),
    (InferConfig, '[filter]\ntype = "median"\n', "FilterConfig.type must be one of"),
    (InferConfig, "[filter]\ncutoff_hz = -6\n", "FilterConfig.cutoff_hz must be > 0"),
    (FusionTrainConfig, "min_visible_views = 0\n", "min_visible_views must be >= 1"),
    (FusionTrainConfig, "lr = 0\n", "lr must be > 0"),
    (FusionTrainConfig, '[fusion]\nlam = "half"\n', "fusion.lam: expected a number"),
    (BackboneConfig, "[model]\ndepth = 51\n", "depth must be one of"),
    (BackboneConfig, "epochs = 0\n", "epochs must be >= 1"),
    (EvalConfig, "camera_counts = [1, 3]\n", "camera_counts must be >= 2"),
    (GenerateConfig, "[rig]\nazimuth_offset_deg = nan\n", "azimuth_offset_deg must be finite"),
    (GenerateConfig, "[rig]\nheights = [0.9, inf]\n", "heights must be finite"),
    (InferConfig, "association_max_px = inf\n", "association_max_px must be finite"),
])
def test_config_files_out_of_range_name_the_field(tmp_path, cls, text, match):
    p = tmp_path / "c.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match) as e:
        load_config(p, cls)
    assert "c.toml" in _one_line(e)


@pytest.mark.parametrize("cls", [GenerateConfig, RigConfig, InferConfig, FilterConfig, FusionConfig,
                                 FusionTrainConfig, EvalConfig, BackboneConfig])
def test_every_default_passes_its_own_checks(cls):
    check_fields(cls())


_VALUES = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True),
                    st.text(max_size=5), st.lists(st.integers(-5, 5), max_size=3), st.dictionaries(st.text(max_size=3),
                                                                                                 st.integers(), max_size=2))


def _leaf_keys(cls, prefix=()):
    for f in dataclasses.fields(cls):
        sub = f.default_factory() if f.default_factory is not dataclasses.MISSING else None
        if dataclasses.is_dataclass(sub):
            yield from _leaf_keys(type(sub), prefix + (f.name,))
        else:
            yield prefix + (f.name,)


_KEYS = {cls: sorted(_leaf_keys(cls)) for cls in (GenerateConfig, InferConfig, FusionTrainConfig)}


@settings(max_examples=200, deadline=None)
@given(cls=st.sampled_from(sorted(_KEYS, key=lambda c: c.__name__)), data=st.data())
def test_fuzz_config_values_parse_or_config_error(cls, data):
    """Any value in any field: a valid config, or a ConfigError in one line (never another exception)."""
    key = data.draw(st.sampled_from(_KEYS[cls]))
    value = data.draw(_VALUES)
    updates: dict = {}
    d = updates
    for k in key[:-1]:
        d = d.setdefault(k, {})
    d[key[-1]] = value
    try:
        cfg = merge_config(cls(), updates)
    except ConfigError as exc:
        assert "\n" not in str(exc)
        return
    check_fields(cfg)


_LINES = st.sampled_from(["batch_size = 4", "batch_size = -1", 'method = "ransac"', "fps = nan", "[filter]",
                          "cutoff_hz = 1e400", "frames = [3, 1]", "x = 1", "[[a]]", "= 3", "fps: 30", "- 1",
                          "heatmap_size = [64]", "filter: {type: butterworth}", "\t", "'''", "min_confidence = 0.5"])


@settings(max_examples=150, deadline=None)
@given(lines=st.lists(_LINES, max_size=6), yaml_file=st.booleans(), noise=st.text(max_size=20))
def test_fuzz_config_files_load_or_config_error(tmp_path_factory, lines, yaml_file, noise):
    """Any TOML / YAML text: an InferConfig or one ConfigError line naming the file (never another exception)."""
    p = tmp_path_factory.mktemp("cfg") / ("c.yaml" if yaml_file else "c.toml")
    p.write_text("\n".join(lines) + "\n" + noise)
    try:
        cfg = load_config(p, InferConfig)
    except ConfigError as exc:
        assert "\n" not in str(exc) and str(p) in str(exc), str(exc)
        return
    check_fields(cfg)
