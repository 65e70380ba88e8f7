"""The scenario format's JSON Schema (models/scenario.schema.json, issue 28): generated from the
spec, it accepts every shipped scenario and refuses what Scenario.load refuses without a robot."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import jsonschema
import pytest

from micromacro.exceptions import ScenarioError
from micromacro.studies.scenario.schema import scenario_json_schema, schema_text
from micromacro.studies.scenario.spec import KEYS
from micromacro.studies.scenarios import Scenario, models_dir

SHIPPED = models_dir() / "scenario.schema.json"
CASES = sorted(models_dir().glob("*.toml"))


@pytest.fixture(scope="module")
def validator() -> jsonschema.Draft202012Validator:
    schema = json.loads(SHIPPED.read_text(encoding="utf-8"))
    jsonschema.Draft202012Validator.check_schema(schema)  # a valid draft 2020-12 schema
    return jsonschema.Draft202012Validator(schema)


def test_the_shipped_schema_is_the_generated_one() -> None:
    """models/scenario.schema.json is what the command writes (regenerate it after a format change:
    ``python -m micromacro.studies.scenario.schema models/scenario.schema.json``)."""
    assert SHIPPED.read_text(encoding="utf-8") == schema_text()
    assert json.loads(schema_text()) == scenario_json_schema()


def test_the_command_writes_the_schema(tmp_path: Path) -> None:
    out = tmp_path / "scenario.schema.json"
    subprocess.run([sys.executable, "-m", "micromacro.studies.scenario.schema", str(out)], check=True)
    assert out.read_text(encoding="utf-8") == SHIPPED.read_text(encoding="utf-8")


def test_the_schema_has_every_key_of_the_format() -> None:
    """Every section and key the loader knows (spec.KEYS) is in the schema, and no other."""
    schema = scenario_json_schema()
    props = schema["properties"]
    assert isinstance(props, dict)
    assert {k for k in props if not isinstance(props[k], dict) or "properties" not in props[k]} == set(KEYS[""])
    for section, keys in KEYS.items():
        if section:
            assert tuple(props[section]["properties"]) == keys, section


@pytest.mark.parametrize("path", CASES, ids=lambda p: p.stem)
def test_every_shipped_scenario_is_valid(validator: jsonschema.Draft202012Validator, path: Path) -> None:
    errors = [e.message for e in validator.iter_errors(tomllib.loads(path.read_text(encoding="utf-8")))]
    assert errors == []
    # the first line points editors (taplo, Even Better TOML) at the schema next to the file
    assert path.read_text(encoding="utf-8").splitlines()[0] == "#:schema ./scenario.schema.json"
    assert (path.parent / "scenario.schema.json").is_file()


def _fig3a() -> dict[str, object]:
    return tomllib.loads((models_dir() / "fig3a.toml").read_text(encoding="utf-8"))


def _edited(**edits: object) -> dict[str, object]:
    """fig3a's content with ``section__key = value`` edits (``section__key = ...`` of one section;
    a bare key: the top level; the value ``DROP``: the key removed)."""
    data = copy.deepcopy(_fig3a())
    for name, value in edits.items():
        section, _, key = name.partition("__")
        table: dict[str, object] = data.setdefault(section, {}) if key else data  # type: ignore[assignment]
        key = key or section
        if value == "DROP":
            table.pop(key, None)
        else:
            table[key] = value
    return data


INVALID = {
    "unknown top-level key": _edited(colour="red"),
    "unknown key in [plant]": _edited(plant__colour=1.0),
    "unknown section": _edited(extras__x=1),
    "no robot": _edited(robot="DROP"),
    "negative payload mass": _edited(plant__payload_mass=-1.0),
    "payload mass as a string": _edited(plant__payload_mass="13"),
    "unknown compensation": _edited(compensation="delta"),
    "unknown integrator": _edited(integrator__method="Euler"),
    "atol of three": _edited(integrator__atol=[1e-9, 1e-7, 1e-7]),
    "gravity as a number": _edited(nominal__gravity=1),
    "modes zero": _edited(nominal__modes=0),
    "unknown nominal structure": _edited(nominal__structure="refined"),
    "a kp of zero": _edited(controller__kp=0.0),
    "axes out of range": _edited(controller__axes=[0, 3]),
    "centre of two": _edited(path__centre=[0.0, 0.0]),
    "ki without integral": _edited(controller__ki=5.0),
    "a [run] with the paper's controller": _edited(run__t_final=1.0),
    "kind none with a [path]": _edited(controller__kind="none", run__t_final=1.0),
    "kind pd without [run]": _edited(controller__kind="pd"),
}


@pytest.mark.parametrize("data", INVALID.values(), ids=INVALID.keys())
def test_invalid_files_are_refused_by_the_schema_and_by_the_loader(
    validator: jsonschema.Draft202012Validator, data: dict[str, object], tmp_path: Path
) -> None:
    """Each is refused by the schema and (independently) by Scenario.load: the schema says no
    more than the loader does."""
    assert list(validator.iter_errors(data)), "the schema accepts it"
    with pytest.raises(ScenarioError):
        Scenario(name="bad", data=data, source=models_dir() / "fig3a.toml")


def test_a_valid_edit_passes_both(validator: jsonschema.Draft202012Validator) -> None:
    """The other way round: an edited file both accept (a converged nominal, a table of plant
    segments, the floating base's inertia as a list of three)."""
    data = _edited(nominal__structure="converged", plant__segments={"link1": 10}, plant__structure="converged")
    assert not list(validator.iter_errors(data))
    Scenario(name="ok", data=data, source=models_dir() / "fig3a.toml")
