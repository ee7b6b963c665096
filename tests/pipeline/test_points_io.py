import copy
import json

import pytest

from pipeline import synthetic as syn
from pipeline.points_io import InputError, parse_points, points_document, read_points
from tests.conftest import scene


@pytest.fixture
def doc():
    sc = scene("slab")
    return points_document(syn.correspondences(sc), sc.intrinsics())


def test_round_trip_keeps_every_correspondence(doc):
    pf = parse_points(doc)
    assert [p.id for p in pf.correspondences.planes] == ["ground", "slab"]
    obj = pf.correspondences.objects[1]
    assert obj.plane == 1 and obj.base.sum() == 4 and len(obj.faces) == 6
    assert pf.intrinsics["a"].shape == (3, 3)


def test_vertices_in_another_plane_round_trip():
    """The slab's top corners lie in its top plane (``SceneObject.on_plane``); the file keeps that."""
    from dataclasses import replace

    import numpy as np

    sc = scene("slab")
    corr = syn.correspondences(sc)
    slab = corr.objects[0]
    marked = replace(corr, objects=(replace(slab, on_plane=np.where(slab.base, -1, 1)), *corr.objects[1:]))
    doc = points_document(marked, sc.intrinsics())
    assert doc["objects"][0]["on_plane"] == {f"slab_{i}": "slab" for i in range(4, 8)}
    assert "on_plane" not in doc["objects"][1]
    back = parse_points(json.loads(json.dumps(doc))).correspondences.objects
    assert list(back[0].on_plane) == [-1] * 4 + [1] * 4 and back[1].on_plane is None
    assert "on_plane" not in points_document(corr, sc.intrinsics())["objects"][0]


def mutate(doc, path, value):
    out = copy.deepcopy(doc)
    node = out
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return out


def first_ids(doc, n):
    return list(doc["planes"][0]["points"]["a"])[:n]


@pytest.mark.parametrize(
    "path,value,message",
    [
        (("planes",), KeyError, "planes: expected a non-empty list"),
        (("planes", 0, "id"), 7, "planes\\[0\\].id: expected a non-empty string"),
        (("planes", 0, "points"), KeyError, 'expected a "points" key'),
        (("objects", 0, "vertices", "a", "slab_4"), "x", "expected \\[x, y\\] numbers"),
        (("objects", 0, "vertices", "a", "slab_4"), [1, 2, 3], "expected \\[x, y\\] numbers"),
        (("objects", 0, "plane"), "ceiling", "expected one of the plane ids"),
        (("objects", 0, "base"), ["nope"], "expected a list of vertex ids"),
        (("objects", 0, "faces"), [["slab_0", "zz", "slab_1"]], "known vertex ids"),
        (("objects", 0, "on_plane"), ["slab_4"], "on_plane: expected an object of vertex id: plane id"),
        (("objects", 0, "on_plane"), {"slab_0": "slab"}, "on_plane.slab_0: expected a known vertex id that is not a base"),
        (("objects", 0, "on_plane"), {"slab_4": "roof"}, "on_plane.slab_4: expected one of the plane ids"),
        (("objects", 0, "on_plane"), {"slab_4": "ground"}, "is a base point: list it in base"),
        (("schema",), "other/2", "schema: expected"),
        (("intrinsics", "a"), [[1, 0], [0, 1]], "3x3 matrix"),
    ],
)
def test_malformed_documents_are_one_line_errors(doc, path, value, message):
    with pytest.raises(InputError, match=message) as info:
        parse_points(mutate(doc, path, value))
    assert "\n" not in str(info.value)


def test_fewer_than_four_shared_ids(doc):
    keep = first_ids(doc, 3)
    bad = copy.deepcopy(doc)
    bad["planes"][0]["points"]["b"] = {k: v for k, v in bad["planes"][0]["points"]["b"].items() if k in keep}
    with pytest.raises(InputError, match="3 reference point ids shared.*need at least 4"):
        parse_points(bad)


def test_ids_not_shared_between_views(doc):
    bad = copy.deepcopy(doc)
    pts = bad["planes"][0]["points"]
    pts["b"] = {f"other{i}": v for i, v in enumerate(pts["b"].values())}
    with pytest.raises(InputError, match="0 reference point ids shared"):
        parse_points(bad)


def test_three_collinear_of_four_reference_points(doc):
    bad = copy.deepcopy(doc)
    pts = {"p0": [10, 10], "p1": [50, 10], "p2": [90, 10], "p3": [40, 80]}
    bad["planes"][0]["points"] = {"a": pts, "b": {k: [x + 3, y + 1] for k, (x, y) in pts.items()}}
    with pytest.raises(InputError, match="collinear in view a"):
        parse_points(bad)


@pytest.mark.parametrize("constant", ["NaN", "Infinity", "-Infinity"])
def test_non_finite_numbers(tmp_path, doc, constant):
    text = json.dumps(doc).replace(json.dumps(doc["planes"][0]["points"]["a"][first_ids(doc, 1)[0]][0]), constant, 1)
    path = tmp_path / "p.json"
    path.write_text(text)
    with pytest.raises(InputError, match="finite"):
        read_points(path)


def test_invalid_json_and_missing_file(tmp_path):
    path = tmp_path / "p.json"
    path.write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON: .* line 1"):
        read_points(path)
    with pytest.raises(InputError, match="not found"):
        read_points(tmp_path / "missing.json")
