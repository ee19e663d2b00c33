"""Node parameter schemas: one table per node, read here without rclpy.

A :class:`Schema` lists a node's parameters (:class:`Parameter`: name, type,
default, range, description, live or read-only), in the style of
generate_parameter_library's YAML: the node declares every parameter from it
(:func:`contwrench_ros.nodes.runner.declare_schema`), and the shipped
``config/<node>.yaml`` and the parameter table of the node's doc page are
generated from it (``python -m contwrench_ros.nodes.schema --write``; a test
fails when either drifts). The tables themselves are
:mod:`contwrench_ros.online.estimator_parameters`,
:mod:`contwrench_ros.online.simulator_parameters` and
:mod:`contwrench_ros.online.bridge_parameters`.
"""
from __future__ import annotations

import math
import textwrap
from dataclasses import dataclass, field
from typing import Any

import yaml

#: The parameter types a schema may use (rcl_interfaces ParameterType names, lower case).
TYPES = ("bool", "integer", "double", "string", "double_array", "string_array")

DOCS_BEGIN = "<!-- parameters of {node}: generated from {module} by `python -m contwrench_ros.nodes.schema --write`; do not edit -->"
DOCS_END = "<!-- end of the parameters of {node} -->"


@dataclass(frozen=True)
class Parameter:
    """One node parameter. ``range`` is (min, max) inclusive for numbers (and each array entry)."""

    name: str
    type: str
    default: Any
    description: str
    range: tuple[float, float] | None = None
    live: bool = False  # may be changed with ``ros2 param set`` while the node runs
    dynamic: bool = False  # also accepts another type (a double or a double array)

    def __post_init__(self) -> None:
        if self.type not in TYPES:
            raise ValueError(f"{self.name}: type {self.type!r}; one of {', '.join(TYPES)}")
        check_value(self, self.default)


@dataclass(frozen=True)
class Schema:
    """The parameters of one node, in declaration order."""

    node: str
    module: str  # the module that holds the table (named in generated files)
    doc: str  # the doc page (docs/<doc>) that shows the table
    header: tuple[str, ...]  # comment lines at the top of config/<node>.yaml
    parameters: tuple[Parameter, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        names = [p.name for p in self.parameters]
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise ValueError(f"{self.node}: parameters declared twice: {', '.join(repeated)}")

    def __getitem__(self, name: str) -> Parameter:
        for p in self.parameters:
            if p.name == name:
                return p
        raise KeyError(f"{self.node} has no parameter {name!r}")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    @property
    def live(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters if p.live)

    @property
    def defaults(self) -> dict[str, Any]:
        return {p.name: p.default for p in self.parameters}


def _is_type(value: Any, kind: str) -> bool:
    if kind == "bool":
        return isinstance(value, bool)
    if kind == "integer":
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == "double":
        return isinstance(value, float)
    if kind == "string":
        return isinstance(value, str)
    if kind == "double_array":
        return isinstance(value, (list, tuple)) and all(isinstance(v, float) for v in value)
    return isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value)


def check_value(parameter: Parameter, value: Any) -> None:
    """Raise ValueError naming ``parameter`` when ``value`` has the wrong type or is out of range."""
    kinds = (parameter.type, "double_array") if parameter.dynamic else (parameter.type,)
    if not any(_is_type(value, kind) for kind in kinds):
        raise ValueError(f"{parameter.name}: expected {' or '.join(kinds)}, got {value!r}")
    if parameter.range is None or isinstance(value, (bool, str)):
        return
    low, high = parameter.range
    for v in (value if isinstance(value, (list, tuple)) else [value]):
        if not (math.isfinite(v) and low <= v <= high):
            raise ValueError(f"{parameter.name}: {v!r} outside [{low:g}, {high:g}]")


def yaml_value(value: Any) -> str:
    """``value`` as YAML in flow style (a double stays a double: ``1.0``, ``1.0e-06``)."""
    text = yaml.safe_dump(list(value) if isinstance(value, tuple) else value,
                          default_flow_style=True, width=1000).strip()
    return text[:-3].strip() if text.endswith("...") else text


def _range_text(p: Parameter) -> str:
    if p.range is None:
        return ""
    return f"{p.range[0]:g} .. {p.range[1]:g}"


def config_yaml(schema: Schema) -> str:
    """The text of ``config/<node>.yaml``: every parameter at its default, its description above it."""
    lines = [f"# {line}" if line else "#" for line in schema.header]
    lines += [f"# Generated from {schema.module} by `python -m contwrench_ros.nodes.schema --write`;",
              "# edit the schema, not this file (a test compares them).",
              "/**:", "  ros__parameters:"]
    for p in schema.parameters:
        about = p.description
        extra = [f"range {_range_text(p)}"] if p.range else []
        extra.append("live" if p.live else "read-only")
        about = f"{about} ({', '.join(extra)})"
        lines += textwrap.wrap(about, width=96, break_on_hyphens=False, initial_indent="    # ", subsequent_indent="    #   ")
        lines.append(f"    {p.name}: {yaml_value(p.default)}")
    return "\n".join(lines) + "\n"


def docs_table(schema: Schema) -> str:
    """The Markdown parameter table of the node's doc page, between its begin/end markers."""
    rows = [DOCS_BEGIN.format(node=schema.node, module=schema.module), "",
            "| name | type | default | range | live | meaning |", "|---|---|---|---|---|---|"]
    for p in schema.parameters:
        kind = f"{p.type} (or double_array)" if p.dynamic else p.type
        rows.append(f"| `{p.name}` | {kind} | `{yaml_value(p.default)}` | {_range_text(p)} | "
                    f"{'yes' if p.live else 'no'} | {p.description.replace('|', '/')} |")
    rows += ["", DOCS_END.format(node=schema.node)]
    return "\n".join(rows)


def replace_docs_table(text: str, schema: Schema) -> str:
    """``text`` (a doc page) with its generated table of ``schema`` replaced; ValueError without markers."""
    begin = DOCS_BEGIN.format(node=schema.node, module=schema.module)
    end = DOCS_END.format(node=schema.node)
    start = text.find(begin.split(":")[0])
    stop = text.find(end)
    if start < 0 or stop < start:
        raise ValueError(f"docs/{schema.doc}: no generated parameter table of {schema.node} "
                         f"(markers {begin.split(':')[0]!r} ... {end!r})")
    return text[:start] + docs_table(schema) + text[stop + len(end):]
