"""Issue 24: one parameter schema per node; config/ and the docs' tables are generated from it."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from contwrench_ros.nodes.schema import SCHEMAS, drift, generated_files
from contwrench_ros.online.parameters import Parameter, Schema, check_value, config_yaml, replace_docs_table

REPO = Path(__file__).resolve().parents[2]

# parameters the shipped files lacked before the schema (issue 24)
ONCE_MISSING = {
    "wrench_estimator": {"rod_rate", "rod_timeout", "rod_steps", "marker_force_scale", "marker_torque_scale"},
    "load_cell_sim": {"publish_markers", "marker_rate", "marker_force_scale", "marker_torque_scale"},
}


def test_shipped_config_and_docs_equal_the_schemas():
    stale = drift(REPO)
    assert not stale, (f"{[str(p.relative_to(REPO)) for p in stale]} differ from the node schemas: "
                       "run python -m contwrench_ros.nodes.schema --write")


@pytest.mark.parametrize("schema", SCHEMAS, ids=lambda s: s.node)
def test_config_file_holds_every_parameter_at_its_default(schema):
    document = yaml.safe_load((REPO / "config" / f"{schema.node}.yaml").read_text())
    values = document["/**"]["ros__parameters"]
    assert list(values) == list(schema.names)
    for p in schema.parameters:
        assert values[p.name] == p.default and type(values[p.name]) is type(p.default), p.name
    assert ONCE_MISSING.get(schema.node, set()) <= set(values)


@pytest.mark.parametrize("schema", SCHEMAS, ids=lambda s: s.node)
def test_docs_table_lists_every_parameter(schema):
    text = (REPO / "docs" / schema.doc).read_text()
    for p in schema.parameters:
        assert f"| `{p.name}` |" in text, p.name


def test_drift_is_seen(tmp_path):
    files = generated_files(REPO)
    for path, text in files.items():
        target = tmp_path / path.relative_to(REPO)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(text)
    assert drift(tmp_path) == []
    config = tmp_path / "config" / "haptic_bridge.yaml"
    config.write_text(config.read_text().replace("max_force: 3.0", "max_force: 4.0"))
    doc = tmp_path / "docs" / "simulation.md"
    doc.write_text(doc.read_text().replace("| `seed` |", "| `sead` |"))
    assert sorted(drift(tmp_path)) == sorted([config, doc])


def test_schema_rejects_bad_entries():
    with pytest.raises(ValueError, match="x: expected double"):
        Parameter("x", "double", 1, "an integer default of a double")
    with pytest.raises(ValueError, match="outside"):
        Parameter("x", "double", 5.0, "out of range", (0.0, 1.0))
    with pytest.raises(ValueError, match="twice"):
        Schema("n", "m", "d.md", (), (Parameter("a", "bool", True, ""), Parameter("a", "bool", False, "")))
    dynamic = Parameter("s", "double", 0.0, "one or many", dynamic=True)
    check_value(dynamic, [0.1, 0.2])
    with pytest.raises(ValueError, match="s: expected double or double_array"):
        check_value(dynamic, "0.1")


def test_generated_yaml_reads_back_as_the_schema():
    schema = Schema("n", "m", "d.md", ("head",), (
        Parameter("rcond", "double", 1e-6, "tiny", (1e-15, 1.0)),
        Parameter("names", "string_array", [], "none"),
        Parameter("empty", "string", "", "empty string"),
        Parameter("flag", "bool", True, "a flag", live=True)))
    values = yaml.safe_load(config_yaml(schema))["/**"]["ros__parameters"]
    assert values == {"rcond": 1e-6, "names": [], "empty": "", "flag": True}
    assert isinstance(values["rcond"], float)
    with pytest.raises(ValueError, match="no generated parameter table of n"):
        replace_docs_table("no markers here", schema)
