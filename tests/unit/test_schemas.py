import json
import math

import numpy as np
import pytest

from common import codec, schemas
from common.errors import ValidationError

DESIGN_MESSAGES = [
    "DepthFrame",
    "RangeScan",
    "Odometry",
    "PoseEstimate",
    "Goal",
    "Path",
    "ObstacleEvent",
    "MotionCommand",
    "MotorState",
    "NavState",
    "MapVersion",
    "Map",
    "MapPatch",
    "Stats",
]


def test_every_design_message_has_a_schema_with_examples():
    for name in DESIGN_MESSAGES:
        s = schemas.get(name)
        assert s.raw["title"] == name
        assert s.examples(), f"{name} has no example"


@pytest.mark.parametrize("name", schemas.names())
def test_examples_are_valid_and_survive_the_codec(name):
    s = schemas.get(name)
    json.loads(s.text)
    for ex in s.examples():
        back = s.validate(codec.decode(codec.encode(ex)))
        assert set(ex) <= set(back)


def test_defaults_are_filled():
    g = schemas.get("Goal").validate({"x": 1.0, "y": 2.0})
    assert g["tolerance_m"] == 0.1 and g["stamp_ns"] == 0 and g["id"] == ""


@pytest.mark.parametrize(
    "msg, reason",
    [
        ({"x": math.nan, "y": 1.0}, "nonfinite"),
        ({"x": math.inf, "y": 1.0}, "nonfinite"),
        ({"x": "6", "y": 1.0}, "schema"),
        ({"y": 1.0}, "schema"),
        ({"x": 1.0, "y": 1.0, "colour": "red"}, "schema"),
    ],
)
def test_bad_goals_are_refused_with_a_reason(msg, reason):
    with pytest.raises(ValidationError) as e:
        schemas.get("Goal").validate(msg)
    assert e.value.reason == reason


def test_arrays_are_checked_for_dtype_and_shape():
    s = schemas.get("DepthFrame")
    ok = s.examples()[0]
    s.validate(ok)
    bad = dict(ok, depth_mm=ok["depth_mm"].astype(np.float32))
    with pytest.raises(ValidationError, match="dtype"):
        s.validate(bad)
    with pytest.raises(ValidationError):
        s.validate(dict(ok, depth_mm=np.zeros((3000, 4), np.uint16)))
    with pytest.raises(ValidationError):
        s.validate(dict(ok, depth_mm=np.zeros(12, np.uint16)))


def test_nan_inside_arrays_is_allowed():
    s = schemas.get("RangeScan")
    ex = s.examples()[0]
    ex["ranges_m"][:5] = np.nan
    s.validate(ex)


def test_keys_find_their_schema():
    assert schemas.for_key("kinbot/r1/goal").name == "Goal"
    assert schemas.for_key("kinbot/r7/motor/cmd").name == "MotionCommand"
    assert schemas.for_key("kinbot/r1/planner/stats").name == "Stats"
    assert schemas.for_key("kinbot/site/lab/map/version").name == "MapVersion"
    assert schemas.for_key("kinbot/site/lab/map/patch", query=True).name == "MapPatch"
    assert schemas.for_key("kinbot/sim/r1/truth").name == "Truth"
    assert schemas.for_key("kinbot/r1/unknown/thing/here") is None


def _unbounded(node, where):
    """Fields of a schema without a physical bound: numbers, strings, lists, maps."""
    if isinstance(node, list):
        return [u for i, v in enumerate(node) for u in _unbounded(v, f"{where}[{i}]")]
    if not isinstance(node, dict):
        return []
    out = []
    t = node.get("type")
    if t in ("number", "integer"):
        if not {"minimum", "exclusiveMinimum"} & set(node):
            out.append(f"{where}: no minimum")
        if not {"maximum", "exclusiveMaximum"} & set(node):
            out.append(f"{where}: no maximum")
    if t == "string" and "enum" not in node and "maxLength" not in node:
        out.append(f"{where}: no maxLength")
    if t == "array" and "maxItems" not in node:
        out.append(f"{where}: no maxItems")
    if isinstance(node.get("additionalProperties"), dict) and "maxProperties" not in node:
        out.append(f"{where}: no maxProperties")
    for k, v in node.items():
        if k == "properties":
            out += [u for pk, pv in v.items() for u in _unbounded(pv, f"{where}.{pk}")]
        elif k in ("items", "oneOf", "anyOf", "additionalProperties"):
            out += _unbounded(v, where)
    return out


@pytest.mark.parametrize("name", [n for n in schemas.names() if n != "world"])
def test_every_message_field_states_its_physical_range(name):
    assert _unbounded(schemas.get(name).raw, name) == []


@pytest.mark.parametrize(
    "msg, what",
    [
        ({"x": 1e308, "y": -1e308}, "x"),
        ({"x": 1e5 + 1, "y": 0.0}, "x"),
        ({"x": 1.0, "y": 1.0, "stamp_ns": -1}, "stamp_ns"),
        ({"x": 1.0, "y": 1.0, "stamp_ns": 2**64 - 1}, "stamp_ns"),
        ({"x": 1.0, "y": 1.0, "tolerance_m": 1e9}, "tolerance_m"),
        ({"x": 1.0, "y": 1.0, "id": "g" * 10_000}, "id"),
    ],
)
def test_values_outside_the_physical_range_are_refused(msg, what):
    with pytest.raises(ValidationError, match=what) as e:
        schemas.get("Goal").validate(msg)
    assert e.value.reason == "schema"
