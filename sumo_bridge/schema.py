"""The scenario reference, generated from the schema itself so that it cannot drift.

The schema lives once, on the frozen dataclasses of :mod:`sumo_bridge.scenario_tables` and
on :class:`~sumo_bridge.scenario.Scenario` (each field made by
``schema_field(default, lo, hi, doc=..., choices=...)``). This module walks the fields of
:class:`~sumo_bridge.scenario.Scenario`: its scalars (top level), its dataclass-valued
fields (TOML tables ``[road]`` ...) and its tuples of dataclasses (arrays of tables
``[[vehicles]]``) and the arrays of tables inside a table (``[[road.segments]]``), so a key
or a section added there shows up here with no edit.

``stplan scenario --schema [--format md|json]`` prints it; ``docs/scenario.md`` is its
Markdown (``make docs`` rewrites it; a test checks it is current).

The unit of a key is read from its doc string: the first ``[...]`` that is not a numeric
range (``"road length [m]"`` -> ``m``; ``[-]`` = dimensionless).
"""
from __future__ import annotations

import dataclasses
import inspect
import json
import re
import typing
from typing import Any

from . import scenario as _scenario

__all__ = ["schema", "schema_markdown", "schema_json", "REGENERATE"]

#: how docs/scenario.md is rewritten
REGENERATE = "make docs  (= stplan scenario --schema --format md > docs/scenario.md)"

_UNIT = re.compile(r"\s*\[([^\]\d,.][^\],]*)\]")
_TYPES = {bool: "boolean", int: "integer", float: "number", str: "string"}


def _unit_and_text(doc: str) -> tuple[str, str]:
    m = _UNIT.search(doc)
    if not m:
        return "", doc.strip()
    return m.group(1).strip(), (doc[:m.start()] + doc[m.end():]).strip()


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        return f.default_factory()  # type: ignore[misc]
    return None


def _table_array(typ) -> type | None:
    """The dataclass of an array of tables (``tuple[X, ...]``), else None."""
    args = typing.get_args(typ)
    return args[0] if typing.get_origin(typ) is tuple and args and dataclasses.is_dataclass(args[0]) else None


def _key(f: dataclasses.Field, typ: type) -> dict[str, Any]:
    md = f.metadata
    unit, text = _unit_and_text(md.get("doc", "") or "")
    choices = md.get("choices")
    array = _table_array(typ) is not None
    numbers = typing.get_origin(typ) is tuple and not array  # a range [low, high] of numbers
    default = _default(f)
    return {
        "key": f.name,
        "type": "array of tables" if array else "array of numbers" if numbers else _TYPES.get(typ, getattr(typ, "__name__", str(typ))),
        "default": list(default) if isinstance(default, tuple) else default,
        "unit": unit,
        "min": md.get("lo"),
        "min_excluded": bool(md.get("lo_open")),
        "max": md.get("hi"),
        "choices": list(choices) if choices is not None else None,
        "unset": list(md["unset"]) if isinstance(md.get("unset"), tuple) else md.get("unset"),
        "doc": text,
    }


def _class_doc(cls) -> str:
    return inspect.cleandoc(cls.__doc__ or "").replace("``", "`")  # reST literals as Markdown code


def _keys(cls) -> list[dict[str, Any]]:
    hints = typing.get_type_hints(cls)
    return [_key(f, hints[f.name]) for f in dataclasses.fields(cls) if not f.metadata.get("internal")]


def schema() -> list[dict[str, Any]]:
    """Every section of a scenario file with its keys.

    Returns
    -------
    list of dict
        One entry per section in file order: ``section`` (``""`` for the top level),
        ``kind`` (``"top"``, ``"table"`` or ``"array"`` of tables), ``doc`` and ``keys``,
        each key with ``key``, ``type``, ``default``, ``unit``, ``min``, ``min_excluded``,
        ``max``, ``choices``, ``unset`` (a value outside the range that means "not given") and
        ``doc`` (None where a key has no such bound).
    """
    cls = _scenario.Scenario
    hints = typing.get_type_hints(cls)
    top = {"section": "", "kind": "top", "doc": "Scalars at the top of the file.", "keys": []}
    out = [top]
    for f in dataclasses.fields(cls):
        if f.metadata.get("internal"):
            continue
        typ = hints[f.name]
        args = typing.get_args(typ)
        if dataclasses.is_dataclass(typ):
            out.append({"section": f.name, "kind": "table", "doc": _class_doc(typ), "keys": _keys(typ)})
            # arrays of tables inside the table ([[road.segments]]) follow it
            for sub, sub_typ in typing.get_type_hints(typ).items():
                item = _table_array(sub_typ)
                if item is not None:
                    out.append({"section": f"{f.name}.{sub}", "kind": "array", "doc": _class_doc(item), "keys": _keys(item)})
        elif typing.get_origin(typ) is tuple and args and dataclasses.is_dataclass(args[0]):
            out.append({"section": f.name, "kind": "array", "doc": _class_doc(args[0]), "keys": _keys(args[0])})
        else:
            top["keys"].append(_key(f, typ))
    return out


def schema_json() -> str:
    """:func:`schema` as JSON text."""
    return json.dumps({"kind": "stplan-scenario-schema", "sections": schema()}, indent=2) + "\n"


def _literal(v: Any) -> str:
    """A value as it is written in TOML."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, float) and v.is_integer() and abs(v) < 1e15:
        return f"{v:.1f}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_literal(x) for x in v) + "]"
    return repr(v)


def _num(v) -> str:
    return str(int(v)) if float(v).is_integer() and abs(v) < 1e15 else f"{v:g}"


def _bounds(k: dict[str, Any]) -> str:
    if k["choices"] is not None:
        return ", ".join(f"`{_literal(c)}`" for c in k["choices"])
    lo, hi = k["min"], k["max"]
    if lo is None and hi is None:
        return ""
    if hi is None:
        return (">" if k["min_excluded"] else ">=") + f" {_num(lo)}"
    if lo is None:
        return f"<= {_num(hi)}"
    bounds = ("(" if k["min_excluded"] else "[") + f"{_num(lo)}, {_num(hi)}]"
    if k["type"] == "array of numbers":  # a range [low, high]: each within the bounds, low <= high
        return f"{_literal(k['unset'])} or [low, high], each in {bounds}, low <= high"
    unset = f"{_num(k['unset'])} or " if k.get("unset") is not None else ""
    return unset + bounds


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _section_md(s: dict[str, Any]) -> list[str]:
    name = {"top": "Top level", "table": f"`[{s['section']}]`", "array": f"`[[{s['section']}]]` (any number, each a table)"}[s["kind"]]
    lines = [f"## {name}", ""]
    if s["doc"]:
        lines += [s["doc"], ""]
    lines += ["| key | type | default | unit | range / choices | meaning |", "|---|---|---|---|---|---|"]
    for k in s["keys"]:
        full = f"{s['section']}.{k['key']}" if s["kind"] == "table" else (f"{s['section']}[i].{k['key']}" if s["kind"] == "array" else k["key"])
        lines.append(f"| `{full}` | {k['type']} | `{_literal(k['default'])}` | {_cell(k['unit'])} | {_cell(_bounds(k))} | {_cell(k['doc'])} |")
    return lines + [""]


_INTRO = """# Scenario file reference

<!-- Generated from the schema in sumo_bridge/scenario_tables.py by `stplan scenario --schema --format md`;
do not edit by hand: `make docs` rewrites this file (a test checks it is current). -->

A scenario file is TOML and describes one co-simulation run: the road, the background
traffic, the automated tractor-semitrailer ("ego"), scripted surrounding vehicles, the
planner and the simulation settings. An example with comments is `scenarios/case1.toml`.

- **Every key is optional**: a missing key takes its default (the `default` column).
  `stplan scenario FILE` prints a file resolved, with every key and default.
- **Units** are in the key names where they are not SI (`speed_kmh`, `payload_t`) and in the
  `unit` column (`-` = dimensionless). A `number` also accepts an integer; an `integer` does
  not accept a number (`lanes = 3.0` is an error: write `lanes = 3`). A range `0 or (a, b]`
  means 0 ("not set") or a value in the range.
- **Validation is strict**: an unknown key, a wrong type, a value outside its range or
  choices, and values that contradict each other (a lane that does not exist, a vehicle off
  the road, the truck or a scripted vehicle faster than the speed limit, `change_at_s`
  without `change_to_kmh`, a custom alignment whose carriageway runs into itself or that
  netconvert cannot build as asked, ...) stop the command with a one-line `error: ...` that
  names the key (exit code 2), before anything is written.
- The file is UTF-8; a byte-order mark at its start is allowed.
- **Overrides** use dotted keys: `stplan simulate FILE --set traffic.flow_veh_h_lane=800
  --set vehicles[0].speed_kmh=60 --set road.alignment=s_curve_r800` (an element of an array
  inside a table: `road.segments[2].radius_m=600`), and the same keys are the axes of a sweep file.
- Paths (`planner.cluster`, `planner.surrogate`) are relative to the scenario file.
- Times of scripted events count from the truck's departure (the end of the warm-up).
"""


def schema_markdown() -> str:
    """:func:`schema` as the Markdown page ``docs/scenario.md``."""
    lines = [_INTRO]
    for s in schema():
        lines += _section_md(s)
    return "\n".join(lines).rstrip() + "\n"
