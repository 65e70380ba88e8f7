"""The scenario format as a JSON Schema (draft 2020-12), generated from the spec's section types.

Editors validate TOML files with it (e.g. Taplo / Even Better TOML: ``#:schema
./scenario.schema.json`` on a file's first line, or a schema association). The schema is built
from :mod:`.spec` (every section's keys, in order; each key's schema from :mod:`.values`) with the
rules that need no robot: the keys each compensation reads, the other controller kinds' keys and
their required ``[run] t_final``, ``robot`` required. It says less than the checks at load (a
number's finiteness, the budgets, the robot's joints and links), never more: a file it refuses,
:meth:`~micromacro.studies.scenarios.Scenario.load` refuses too.

``python -m micromacro.studies.scenario.schema [OUT]`` writes it (default: stdout); the shipped
copy is ``models/scenario.schema.json`` (``tests/test_scenario_schema.py`` holds it to this).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import fields
from pathlib import Path

from ..open_scenarios import KIND_KEYS
from .spec import ADAPTIVE_KEYS, INTEGRAL_KEYS, SECTIONS, Section


def section_schema(cls: type[Section]) -> dict[str, object]:
    """The JSON Schema of one section: its keys (no others), each key's own schema."""
    return {
        "type": "object",
        "properties": {f.name: f.metadata["schema"] for f in fields(cls)},
        "additionalProperties": False,
    }


def _rules() -> list[dict[str, object]]:
    """The rules between keys that need no robot (as :func:`~.spec.parse` checks them)."""
    rules: list[dict[str, object]] = []
    compensation_keys: tuple[tuple[tuple[str, ...], str], ...] = (
        (INTEGRAL_KEYS, "integral"),
        (ADAPTIVE_KEYS, "adaptive"),
    )
    for keys, comp in compensation_keys:
        rules.append(
            {  # [controller] integral / adaptive keys need their compensation
                "if": {
                    "required": ["controller"],
                    "properties": {"controller": {"anyOf": [{"required": [k]} for k in keys]}},
                },
                "then": {"required": ["compensation"], "properties": {"compensation": {"const": comp}}},
            }
        )
    open_keys = sorted({k for ks in KIND_KEYS.values() for k in ks})
    paper_only = ["path", "rest", "limits", "sensors"]
    rules.append(
        {  # another controller kind: its own keys, [run] t_final, none of the paper's sections
            "if": {
                "required": ["controller"],
                "properties": {
                    "controller": {"required": ["kind"], "not": {"properties": {"kind": {"const": "constraint"}}}}
                },
            },
            "then": {
                "required": ["run"],
                "properties": {"run": {"required": ["t_final"]}, "compensation": {"const": "none"}},
                "not": {"anyOf": [{"required": [s]} for s in paper_only]},
            },
            "else": {  # the paper's controller: no other kind's keys, no [start] nor [run]
                "not": {
                    "anyOf": [
                        {"required": ["start"]},
                        {"required": ["run"]},
                        {
                            "required": ["controller"],
                            "properties": {"controller": {"anyOf": [{"required": [k]} for k in open_keys]}},
                        },
                    ]
                }
            },
        }
    )
    for kind, own in KIND_KEYS.items():
        allowed = {"kind", *own}
        rules.append(
            {
                "if": {
                    "required": ["controller"],
                    "properties": {"controller": {"required": ["kind"], "properties": {"kind": {"const": kind}}}},
                },
                "then": {"properties": {"controller": {"propertyNames": {"enum": sorted(allowed)}}}},
            }
        )
    rules.append(
        {  # integral_time_constant sets kp, kv and ki: either it or the gains
            "if": {"required": ["controller"], "properties": {"controller": {"required": ["integral_time_constant"]}}},
            "then": {"properties": {"controller": {"not": {"anyOf": [{"required": [k]} for k in ("kp", "kv", "ki")]}}}},
        }
    )
    return rules


def scenario_json_schema() -> dict[str, object]:
    """The JSON Schema of a scenario file (its TOML content as JSON), from the spec."""
    top, *sections = SECTIONS
    properties: dict[str, object] = {f.name: f.metadata["schema"] for f in fields(top)}
    for cls in sections:
        properties[cls.NAME] = {**section_schema(cls), "description": f"[{cls.NAME}] ({(cls.__doc__ or '').strip()})"}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "micromacro scenario",
        "description": "A micromacro scenario file (models/*.toml); every key: micromacro.studies.scenarios.",
        "type": "object",
        "properties": properties,
        "required": ["robot"],
        "additionalProperties": False,
        "allOf": _rules(),
    }


def schema_text() -> str:
    """The schema as the shipped file holds it (sorted keys, two-space indent, a final newline)."""
    return json.dumps(scenario_json_schema(), indent=2, sort_keys=True) + "\n"


def main(argv: list[str] | None = None) -> int:
    """``python -m micromacro.studies.scenario.schema [OUT]``: write the schema to OUT (or stdout)."""
    parser = argparse.ArgumentParser(
        prog="python -m micromacro.studies.scenario.schema",
        description="Write the JSON Schema of the scenario format (generated from the spec).",
        epilog="example: python -m micromacro.studies.scenario.schema models/scenario.schema.json",
    )
    parser.add_argument("out", nargs="?", type=Path, help="the file to write (default: standard output)")
    args = parser.parse_args(argv)
    if args.out is None:
        sys.stdout.write(schema_text())
    else:
        args.out.write_text(schema_text(), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
