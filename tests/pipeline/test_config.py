import pytest

from pipeline.config import PRESETS, ConfigError, resolve, to_toml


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


def test_detector_options_are_nested_with_their_own_defaults():
    """The run's detector options are the detectors' option classes, defaults included."""
    from detectors.options import EpipoleOptions, FaceOptions, FeatureOptions, MultiPlaneOptions, RegionOptions

    detect = resolve().detect
    assert detect.features == FeatureOptions() and detect.features.contrast_threshold == 0.01
    assert detect.planes == MultiPlaneOptions() and detect.planes.max_planes == 3
    assert detect.planes.homography.min_inliers == 30
    assert detect.regions == RegionOptions() and detect.regions.grabcut_model_scale == 0.35
    assert detect.faces == FaceOptions() and detect.epipole == EpipoleOptions()


@pytest.mark.parametrize("name", list(PRESETS))
def test_presets_are_overrides_on_the_default_tree(name):
    from pipeline.config import PRESET_OVERRIDES, Config, apply_overrides, to_dict

    assert PRESETS[name] == apply_overrides(Config(preset=name), PRESET_OVERRIDES[name])
    # the detector options are the same in every preset; only the detection size differs
    default = to_dict(Config())["detect"]
    ours = to_dict(PRESETS[name])["detect"]
    assert {k: v for k, v in ours.items() if k != "max_side"} == {k: v for k, v in default.items() if k != "max_side"}


@pytest.mark.parametrize("name", list(PRESETS))
def test_nested_keys_round_trip(tmp_path, name):
    config = resolve(name, None, ["detect.features.max_keypoints=3000", "detect.planes.homography.threshold_px=3",
                                  "detect.feature_backend=opencv_orb", "detect.regions.grabcut_scale=0.5"])
    assert config.detect.features.max_keypoints == 3000 and config.detect.planes.homography.threshold_px == 3.0
    text = to_toml(config)
    assert "[detect.planes.homography]" in text and "[detect.features]" in text
    path = tmp_path / "c.toml"
    path.write_text(text)
    assert resolve(None, path) == config


@pytest.mark.parametrize(
    "assignment,message",
    [
        ("detect.features.contrast_threshold=0",
         r"detect.features.contrast_threshold = 0.0 is out of range: expected a number in \(0, 1\)"),
        ("detect.features.max_keypoints=abc", "detect.features.max_keypoints expects an integer"),
        ("detect.planes.homography.method=lmeds",
         "detect.planes.homography.method = 'lmeds' is not valid: expected one of magsac, ransac"),
        ("detect.planes.max_planes=0", r"detect.planes.max_planes = 0 is out of range: expected an int >= 1"),
        ("detect.regions.plane_diff=30", r"detect.regions.plane_diff = 30.0 is out of range"),
        ("detect.max_side=10", r"expected 0 \(never downscale\) or an int in \[64, 100000\]"),
        ("detect.feature_backend=superpoint", "expected one of opencv_sift, opencv_orb"),
        ("detect.features=opencv_orb", "'detect.features' is a section"),
        ("detect.planes.foo=1",
         r"unknown config key 'detect.planes.foo'.*detect.planes.homography, detect.planes.max_planes"),
    ],
)
def test_bad_nested_values_are_one_line_errors_naming_the_key(assignment, message):
    with pytest.raises(ConfigError, match=message) as info:
        resolve("balanced", None, [assignment])
    assert "\n" not in str(info.value)
