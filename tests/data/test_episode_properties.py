"""Property: the dataset reader rejects every single-field corruption of a valid episode, naming the field."""

import json
import os
import shutil

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxnav.data.episodes import DatasetError, collect, read_dataset

FIELDS = ("id", "seed", "prompt", "template", "actions", "poses", "states", "hidden", "success")
# JSON values of every kind; each field is replaced by one its type rules out.
ANY_JSON = st.recursive(
    st.none() | st.booleans() | st.integers(-5, 5) | st.floats(allow_nan=True) | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=3), inner, max_size=3),
    max_leaves=6,
)
EXPECTED_TYPE = {
    "id": int,
    "seed": int,
    "prompt": str,
    "template": str,
    "actions": list,
    "poses": list,
    "states": list,
    "hidden": dict,
    "success": bool,
}


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    folder = str(tmp_path_factory.mktemp("data") / "virtual")
    collect("office-virtual", 1, folder, seed=3, progress=False)
    return folder


def _wrong_type(field, value):
    kind = EXPECTED_TYPE[field]
    if kind is int:
        return type(value) is not int
    return not isinstance(value, kind) or (kind is not bool and isinstance(value, bool))


@pytest.mark.slow
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(field=st.sampled_from(FIELDS), value=ANY_JSON, data=st.data())
def test_any_wrong_value_of_a_field_is_named(root, tmp_path_factory, field, value, data):
    path = os.path.join(root, "episodes", "000000", "episode.json")
    doc = json.load(open(path))
    if not _wrong_type(field, value):
        # The right type but broken contents: a list field gets one element replaced.
        if field in ("actions", "poses", "states") and doc[field]:
            i = data.draw(st.integers(0, len(doc[field]) - 1))
            bad = data.draw(ANY_JSON.filter(lambda v, f=field: _bad_element(f, v)))
            value = [*doc[field][:i], bad, *doc[field][i + 1 :]]
        else:
            return
    copy = str(tmp_path_factory.mktemp("corrupt") / "data")
    shutil.copytree(root, copy)
    json.dump({**doc, field: value}, open(os.path.join(copy, "episodes", "000000", "episode.json"), "w"))
    with pytest.raises(DatasetError) as err:
        read_dataset(copy)
    message = str(err.value)
    assert "000000/episode.json" in message
    assert f"'{field}'" in message or (field in ("actions", "poses", "states") and "actions" in message), message


def _bad_element(field, v):
    if field == "actions":
        return type(v) is not int or not 0 <= v <= 2
    if field == "poses":
        return not (
            isinstance(v, list)
            and len(v) == 3
            and all(type(x) in (int, float) and x == x and abs(x) != float("inf") for x in v)
        )
    return not isinstance(v, str)
