"""One tiny render: the generator still runs and its truth is consistent."""
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import script_module

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    if importlib.util.find_spec("mitsuba") is None:
        pytest.skip("mitsuba not installed (pip install .[render])")
    gen = script_module("data/generate.py")
    gen.init_mitsuba()   # llvm_ad_rgb when libLLVM is found, else scalar_rgb
    out = tmp_path_factory.mktemp("render")
    gen.generate("box_markers", out, scale=0.1, spp=8, n_light=8, verbose=False)
    return gen, out / "box_markers"


def test_tiny_render_files(tiny):
    import cv2
    _, d = tiny
    for v in "ab":
        im = cv2.imread(str(d / f"{v}.png"))
        assert im.shape == (48, 64, 3) and im.std() > 5
    z = np.load(d / "truth.npz")
    assert z["vis_a"].shape == (48, 64) and z["plane_id_b"].dtype == np.int8


def test_tiny_render_truth_consistent(tiny):
    """Geometry of the tiny render lands where its truth says, and matches the
    committed full-size scene through the pixel-centre scaling convention."""
    import cv2
    _, d = tiny
    sj = json.loads((d / "scene.json").read_text())
    pj = json.loads((d / "points.json").read_text())
    z = np.load(d / "truth.npz")
    full = json.loads((ROOT / "data/scenes/box_markers/scene.json").read_text())
    s = 0.1
    S = np.array([[s, 0, (s - 1) / 2], [0, s, (s - 1) / 2], [0, 0, 1.0]])   # x' = s (x + .5) - .5
    Hf = np.asarray(full["planes"][0]["homography_ab"])
    Ht = S @ Hf @ np.linalg.inv(S)
    assert np.allclose(Ht / Ht[2, 2], sj["planes"][0]["homography_ab"], atol=1e-9)
    for v in "ab":
        # reference points of the ground are on ground pixels
        pts = np.array(list(pj["planes"][0]["points"][v].values()))
        r = np.round(pts).astype(int)
        assert (z[f"plane_id_{v}"][r[:, 1], r[:, 0]] == 0).mean() >= 0.9
        # the box: its projected model covers its object pixels, and they are red
        V = np.array(list(pj["objects"][0]["vertices"][v].values()), np.float32)
        hull = cv2.convexHull(V).reshape(-1, 2)
        obj = z[f"object_id_{v}"] == 0
        ys, xs = np.nonzero(obj)
        inside = [cv2.pointPolygonTest(hull, (float(x), float(y)), True) > -1.0 for x, y in zip(xs, ys)]
        assert obj.sum() > 10 and np.mean(inside) == 1.0
        im = cv2.imread(str(d / f"{v}.png"))[..., ::-1].astype(float)
        redness = im[..., 0] - im[..., 1:].mean(-1)
        ground = z[f"plane_id_{v}"] == 0
        assert redness[obj].mean() > redness[ground].mean() + 20
        vis = z[f"vis_{v}"]
        assert np.array_equal(np.isfinite(vis), ground | (z[f"plane_id_{v}"] > 0))
        assert np.nanmin(vis) >= 0 and np.nanmax(vis) <= 1 and np.nanmin(vis) < 1
