import pytest

from pipeline.config import ConfigError, PRESETS, resolve, to_toml


def test_unknown_key_lists_the_valid_ones():
    with pytest.raises(ConfigError, match=r"unknown config key 'shadow.light'.*shadow.lights"):
        resolve("balanced", None, ["shadow.light=3"])


@pytest.mark.parametrize(
    "assignment,message",
    [
        ("shadow.lights=0", "out of range"),
        ("shadow.lights=abc", "expects an integer"),
        ("shadow.method=magic", "expected one of closed-form, paper"),
        ("shadow.strength=2", "out of range"),
        ("shadow.light_range=1,0", "mu0 <= mu1"),
        ("shadow.exact=maybe", "true or false"),
        ("shadow=3", "is a section"),
    ],
)
def test_bad_values_are_errors_naming_the_key(assignment, message):
    with pytest.raises(ConfigError, match=message):
        resolve("balanced", None, [assignment])


def test_unknown_preset_lists_presets():
    with pytest.raises(ConfigError, match="expected one of fast, balanced, accurate"):
        resolve("fastest")


@pytest.mark.parametrize("name", list(PRESETS))
def test_toml_round_trip_reproduces_the_config(tmp_path, name):
    config = resolve(name, None, ["shadow.lights=64", "shadow.exact=false", "shadow.light_range=-0.5,2"])
    path = tmp_path / "c.toml"
    path.write_text(to_toml(config))
    assert resolve(None, path) == config


def test_bad_toml_is_one_line(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[shadow\nlights = 3")
    with pytest.raises(ConfigError, match="not valid TOML") as info:
        resolve(None, path)
    assert "\n" not in str(info.value)


def test_presets_differ_where_documented():
    assert not resolve("fast").refine.enabled
    assert resolve("balanced").refine.enabled and resolve("balanced").shadow.exact
    assert resolve("accurate").refine.max_iter > resolve("balanced").refine.max_iter
