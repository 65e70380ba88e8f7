"""The small helpers the type check brought in (issue 28, item 2): each refuses bad input with a
message naming the item, where the code before failed with an AttributeError or a TypeError."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from micromacro.exceptions import ResultFileError, SweepError, URDFError
from micromacro.model.geometry import sub_element
from micromacro.results.schema import path_from_description
from micromacro.studies.sweep.spec import Range
from micromacro.validate import is_number


def test_sub_element_returns_the_child_or_names_what_is_missing() -> None:
    joint = ET.fromstring('<joint name="elbow" type="revolute"><parent link="upper"/><origin xyz="0 0 1"/></joint>')
    assert sub_element(joint, "parent") is joint.find("parent")
    with pytest.raises(URDFError) as err:
        sub_element(joint, "child")
    assert str(err.value) == "<joint name='elbow'> has no <child>"
    box = ET.fromstring('<visual><geometry><box size="1 1 1"/></geometry></visual>')
    assert sub_element(box, "geometry/box").get("size") == "1 1 1"


def test_is_number_accepts_numbers_not_booleans_or_strings() -> None:
    accepted = [3, 2.5, np.int64(4), np.float32(1.5)]
    refused = [True, np.bool_(False), "1.0", None, [1.0], np.array([1.0])]
    assert [is_number(v) for v in accepted] == [True] * len(accepted)
    assert [is_number(v) for v in refused] == [False] * len(refused)


def test_a_grid_axis_needs_its_count() -> None:
    assert Range("kp", 1.0, 2.0, 3).grid_n == 3
    assert np.array_equal(np.linspace(1.0, 2.0, Range("kp", 1.0, 2.0, 3).grid_n), [1.0, 1.5, 2.0])
    with pytest.raises(SweepError) as err:
        Range("kp", 1.0, 2.0).grid_n  # noqa: B018 - the property raises
    assert err.value.argument == "kp"
    assert "NAME=LO:HI:N" in str(err.value)


def test_a_saved_path_must_be_a_table() -> None:
    with pytest.raises(ResultFileError, match=r"cannot rebuild a path from 'arc'"):
        path_from_description("arc")
    with pytest.raises(ResultFileError, match=r"of type 'Spiral'"):
        path_from_description({"type": "Spiral"})
    arc = path_from_description({"type": "ArcPath", "radius": 1.5, "centre": [0.0, 0.0, 0.5]})
    assert (arc.radius, arc.centre) == (1.5, (0.0, 0.0, 0.5))
