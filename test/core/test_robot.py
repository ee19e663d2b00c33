"""Robot descriptions: shipped presets, YAML validation, round trips, safe loading."""
from __future__ import annotations

import dataclasses
import copy
import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from contwrench_ros.core.robot import (
    Backbone,
    RobotDescriptionError,
    load_preset,
    load_robot,
    preset_path,
    robot_from_dict,
    robot_to_dict,
    save_robot,
    simple_robot,
)

PACKAGE_DIR = Path(__file__).resolve().parents[2] / "contwrench_ros"

# A valid two-segment description in the documented format (docs/conventions.md).
BASE = {
    "name": "two_segment",
    "backbone_radius": 0.003,
    "youngs_modulus": 62.0e9,
    "gravity": [0.0, 0.0, 0.0],
    "segments": [
        {"length": 0.05,
         "primary": {"outer_diameter": 0.000889, "inner_diameter": 0.000762},
         "secondary": {"outer_diameter": 0.000889, "inner_diameter": 0.000762},
         "mass_per_length": 0.0, "kappa": 1.0, "theta_c": 0.0},
        {"length": 0.04,
         "primary": {"outer_diameter": 0.000635, "inner_diameter": 0.000508},
         "secondary": {"outer_diameter": 0.000635, "inner_diameter": 0.000508}},
    ],
}


def _write(tmp_path: Path, spec, name: str = "robot.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(spec, sort_keys=False), encoding="utf-8")
    return path


def _modified(change) -> dict:
    spec = copy.deepcopy(BASE)
    change(spec)
    return spec


def _tube_ei(outer: float, inner: float, modulus: float = 62.0e9) -> float:
    return modulus * math.pi * (outer**4 - inner**4) / 64.0


# --------------------------------------------------------------------------- presets


def test_table_ii_preset_has_the_papers_values():
    robot = load_preset("xu_simaan_2010")
    assert robot.name == "xu_simaan_2010"
    assert robot.n_segments == 3 and robot.n_config == 6 and robot.n_joints == 9
    np.testing.assert_allclose(robot.lengths, [0.050, 0.040, 0.030], rtol=0, atol=1e-15)
    np.testing.assert_allclose(robot.radii, [0.003] * 3, rtol=0, atol=1e-15)
    np.testing.assert_allclose(robot.kappas, [1.076, 1.075, 1.132], rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.rad2deg(robot.theta_cs), [7.2, 7.3, 12.7], rtol=1e-12)
    tubes = [(0.000889, 0.000762), (0.000635, 0.000508), (0.000400, 0.0)]
    expected_ei = [_tube_ei(D, d) for D, d in tubes]
    np.testing.assert_allclose(robot.ei_primary, expected_ei, rtol=1e-12)
    np.testing.assert_allclose(robot.ei_secondary, expected_ei, rtol=1e-12)
    for seg, (D, d) in zip(robot.segments, tubes):
        assert seg.primary.youngs_modulus == 62.0e9
        assert seg.primary.outer_diameter == D and seg.primary.inner_diameter == d
    np.testing.assert_array_equal(robot.gravity, np.zeros(3))
    np.testing.assert_array_equal(robot.gammas, np.zeros(3))
    np.testing.assert_array_equal(robot.load_cell_offsets, np.zeros(9))
    assert robot.joint_names == [f"seg{t}_b{i}" for t in (1, 2, 3) for i in (1, 2, 3)]
    assert robot.configuration_names == ["theta_1", "delta_1", "theta_2", "delta_2", "theta_3", "delta_3"]
    assert not robot.nested_backbone_energy


def test_default_preset_is_table_ii():
    assert preset_path() == preset_path("xu_simaan_2010")
    assert load_preset().name == "xu_simaan_2010"


def test_one_segment_preset_is_segment_one_of_table_ii_ideal_model():
    robot = load_preset("one_segment")
    assert robot.n_segments == 1
    assert robot.lengths.tolist() == [0.05]
    assert robot.kappas.tolist() == [1.0] and robot.theta_cs.tolist() == [0.0]
    np.testing.assert_allclose(robot.ei_primary, [_tube_ei(0.000889, 0.000762)], rtol=1e-12)


def test_unknown_preset_names_it():
    with pytest.raises(RobotDescriptionError, match="no_such_robot"):
        preset_path("no_such_robot")


# --------------------------------------------------------------------------- valid input


def test_base_description_loads(tmp_path):
    robot = load_robot(_write(tmp_path, BASE))
    assert robot.n_segments == 2
    np.testing.assert_allclose(robot.ei_secondary[1], _tube_ei(0.000635, 0.000508), rtol=1e-12)
    # defaults of the optional segment keys
    assert robot.kappas[1] == 1.0 and robot.theta_cs[1] == 0.0 and robot.gammas[1] == 0.0


def test_yaml12_exponent_spelling_is_a_number(tmp_path):
    # PyYAML (YAML 1.1) reads "62.0e9" as a string; the interface documents this spelling.
    text = yaml.safe_dump(BASE, sort_keys=False)
    text = re.sub(r"youngs_modulus: .*", "youngs_modulus: 62.0e9", text)
    assert "62.0e9" in text
    path = tmp_path / "spelled.yaml"
    path.write_text(text, encoding="utf-8")
    robot = load_robot(path)
    assert robot.segments[0].primary.youngs_modulus == 62.0e9
    np.testing.assert_allclose(robot.ei_primary[0], _tube_ei(0.000889, 0.000762), rtol=1e-12)


def test_zero_bending_stiffness_secondary_is_valid_tendon(tmp_path):
    spec = _modified(lambda s: s["segments"][0].__setitem__("secondary", {"bending_stiffness": 0.0}))
    robot = load_robot(_write(tmp_path, spec))
    assert robot.ei_secondary[0] == 0.0
    assert robot.ei_primary[0] > 0.0


def test_bending_stiffness_and_per_backbone_modulus(tmp_path):
    def change(s):
        s["segments"][0]["primary"] = {"bending_stiffness": 1.5e-3}
        s["segments"][1]["secondary"]["youngs_modulus"] = 50e9

    robot = load_robot(_write(tmp_path, _modified(change)))
    assert robot.ei_primary[0] == 1.5e-3
    np.testing.assert_allclose(robot.ei_secondary[1], _tube_ei(0.000635, 0.000508, 50e9), rtol=1e-12)


def test_per_segment_backbone_radius(tmp_path):
    spec = _modified(lambda s: s["segments"][1].__setitem__("backbone_radius", 0.002))
    robot = load_robot(_write(tmp_path, spec))
    assert robot.radii.tolist() == [0.003, 0.002]


# --------------------------------------------------------------------------- errors name the key


def _set(path: tuple, value):
    def change(spec):
        node = spec
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value
    return change


def _delete(path: tuple):
    def change(spec):
        node = spec
        for key in path[:-1]:
            node = node[key]
        del node[path[-1]]
    return change


ERROR_CASES = {
    "unknown top-level key": (_set(("colour",), "red"), ["colour", "unknown"]),
    "unknown segment key": (_set(("segments", 0, "lenght"), 0.05), ["segments[0]", "lenght"]),
    "unknown backbone key": (_set(("segments", 1, "primary", "wall"), 1.0),
                             ["segments[1].primary", "wall"]),
    "missing segments": (_delete(("segments",)), ["segments"]),
    "empty segments": (_set(("segments",), []), ["segments"]),
    "missing length": (_delete(("segments", 0, "length")), ["segments[0]", "length"]),
    "missing primary": (_delete(("segments", 1, "primary")), ["segments[1]", "primary"]),
    "missing outer diameter": (_delete(("segments", 0, "secondary", "outer_diameter")),
                               ["segments[0].secondary", "outer_diameter"]),
    "missing radius": (_delete(("backbone_radius",)), ["backbone_radius"]),
    "missing modulus": (_delete(("youngs_modulus",)), ["youngs_modulus"]),
    "string length": (_set(("segments", 0, "length"), "long"), ["segments[0].length", "number"]),
    "list length": (_set(("segments", 0, "length"), [0.05]), ["segments[0].length", "number"]),
    "bool length": (_set(("segments", 0, "length"), True), ["segments[0].length", "number"]),
    "string modulus": (_set(("youngs_modulus",), "steel"), ["youngs_modulus", "number"]),
    "bool kappa": (_set(("segments", 0, "kappa"), False), ["segments[0].kappa", "number"]),
    "negative length": (_set(("segments", 1, "length"), -0.04), ["segments[1].length", "> 0"]),
    "zero length": (_set(("segments", 1, "length"), 0.0), ["segments[1].length", "> 0"]),
    "negative radius": (_set(("backbone_radius",), -0.003), ["backbone_radius", "> 0"]),
    "negative mass": (_set(("segments", 0, "mass_per_length"), -1.0), ["segments[0].mass_per_length"]),
    "negative stiffness": (_set(("segments", 0, "secondary"), {"bending_stiffness": -1.0}),
                           ["segments[0].secondary.bending_stiffness"]),
    "inner equals outer": (_set(("segments", 0, "primary", "inner_diameter"), 0.000889),
                           ["segments[0].primary.inner_diameter", "outer_diameter"]),
    "inner above outer": (_set(("segments", 1, "secondary", "inner_diameter"), 0.001),
                          ["segments[1].secondary.inner_diameter", "outer_diameter"]),
    "negative inner": (_set(("segments", 1, "secondary", "inner_diameter"), -0.0001),
                       ["segments[1].secondary.inner_diameter"]),
    "inner without outer": (_set(("segments", 0, "primary"), {"bending_stiffness": 1e-3, "inner_diameter": 1e-4}),
                            ["segments[0].primary", "inner_diameter", "outer_diameter"]),
    "no stiffness at all": (_set(("segments", 0, "primary"), {"bending_stiffness": 0.0}),
                            None),  # completed below (both backbones zero)
    "offsets wrong length": (_set(("load_cell_offsets",), [0.0] * 5),
                             ["load_cell_offsets", "6", "5"]),
    "offsets not a list": (_set(("load_cell_offsets",), 0.5), ["load_cell_offsets"]),
    "offset string": (_set(("load_cell_offsets",), [0.0] * 5 + ["x"]), ["load_cell_offsets[5]"]),
    "gravity wrong length": (_set(("gravity",), [0.0, -9.81]), ["gravity", "3"]),
    "nan length": (_set(("segments", 0, "length"), float("nan")), ["segments[0].length", "finite"]),
    "inf modulus": (_set(("youngs_modulus",), float("inf")), ["youngs_modulus", "finite"]),
    "nan offset": (_set(("load_cell_offsets",), [0.0] * 5 + [float("nan")]),
                   ["load_cell_offsets[5]", "finite"]),
    "inf gravity": (_set(("gravity",), [0.0, float("-inf"), 0.0]), ["gravity[1]", "finite"]),
    "theta_c out of range": (_set(("segments", 0, "theta_c"), 2.0), ["segments[0].theta_c"]),
    "name not a string": (_set(("name",), 12), ["name"]),
    "nested option not bool": (_set(("nested_backbone_energy",), "yes"), ["nested_backbone_energy"]),
    "segment not a mapping": (_set(("segments", 1), [0.04]), ["segments[1]", "mapping"]),
    "radius beyond length": (_set(("segments", 1, "backbone_radius"), 0.05),
                             ["segments[1].backbone_radius"]),
}


@pytest.mark.parametrize("case", sorted(ERROR_CASES))
def test_invalid_description_error_names_file_and_key(tmp_path, case):
    change, fragments = ERROR_CASES[case]
    spec = _modified(change)
    if case == "no stiffness at all":
        spec["segments"][0]["secondary"] = {"bending_stiffness": 0.0}
        fragments = ["segments[0]", "stiffness"]
    path = _write(tmp_path, spec)
    with pytest.raises(RobotDescriptionError) as info:
        load_robot(path)
    message = str(info.value)
    assert message.startswith(str(path)), message
    assert "\n" not in message
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"


def test_yaml_syntax_error_names_file(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("name: x\nsegments: [ {length: 0.05,\n", encoding="utf-8")
    with pytest.raises(RobotDescriptionError, match=r"broken\.yaml: not valid YAML"):
        load_robot(path)


def test_missing_file_names_file(tmp_path):
    path = tmp_path / "absent.yaml"
    with pytest.raises(RobotDescriptionError, match=r"absent\.yaml: cannot read"):
        load_robot(path)


@pytest.mark.parametrize("text", ["", "- 1\n- 2\n", "just a string\n"])
def test_document_that_is_not_a_mapping_is_rejected(tmp_path, text):
    path = tmp_path / "odd.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(RobotDescriptionError, match="mapping"):
        load_robot(path)


def test_yaml_tags_for_python_objects_are_refused(tmp_path):
    path = tmp_path / "evil.yaml"
    path.write_text("name: !!python/object/apply:os.getcwd []\nsegments: []\n", encoding="utf-8")
    with pytest.raises(RobotDescriptionError, match="not valid YAML"):
        load_robot(path)


def test_robot_constructor_checks_offsets_length():
    robot = simple_robot([0.05, 0.04])
    with pytest.raises(RobotDescriptionError, match="load_cell_offsets"):
        robot.replace(load_cell_offsets=np.zeros(5))


# --------------------------------------------------------------------------- round trips


def _assert_same_robot(a, b):
    assert a.name == b.name and a.n_segments == b.n_segments
    for key in ("lengths", "radii", "kappas", "theta_cs", "ei_primary", "ei_secondary", "gammas",
                "gravity", "load_cell_offsets"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    assert a.nested_backbone_energy == b.nested_backbone_energy
    for sa, sb in zip(a.segments, b.segments):
        assert sa == sb


def _rich_robot():
    spec = copy.deepcopy(BASE)
    spec["gravity"] = [0.0, -9.81, 0.0]
    spec["segments"][0]["mass_per_length"] = 0.02
    spec["segments"][0]["kappa"] = 1.07
    spec["segments"][0]["theta_c"] = 0.12
    spec["segments"][1]["secondary"] = {"bending_stiffness": 0.0}
    spec["segments"][1]["backbone_radius"] = 0.0025
    spec["load_cell_offsets"] = [0.1, -0.2, 0.3, 0.0, 0.5, -0.6]
    spec["nested_backbone_energy"] = True
    return robot_from_dict(spec, "rich")


@pytest.mark.parametrize("make", [lambda: load_preset(), lambda: load_preset("one_segment"), _rich_robot])
def test_dict_round_trip(make):
    robot = make()
    again = robot_from_dict(robot_to_dict(robot), "round trip")
    _assert_same_robot(robot, again)


@pytest.mark.parametrize("make", [lambda: load_preset(), _rich_robot])
def test_file_round_trip(tmp_path, make):
    robot = make()
    path = tmp_path / "saved.yaml"
    save_robot(robot, path, header="written by test_robot\nsecond line")
    text = path.read_text(encoding="utf-8")
    assert text.startswith("# written by test_robot\n# second line\n")
    _assert_same_robot(robot, load_robot(path))
    assert [p.name for p in tmp_path.iterdir()] == ["saved.yaml"]  # no temporary file left


def test_second_moment_of_tube():
    assert Backbone.second_moment(0.002, 0.0) == pytest.approx(math.pi * 0.002**4 / 64, rel=1e-15)
    assert Backbone.second_moment(0.002, 0.001) == pytest.approx(math.pi * (0.002**4 - 0.001**4) / 64,
                                                                 rel=1e-15)


# --------------------------------------------------------------------------- safe loading (issue 6 item 7)

FORBIDDEN = {
    "yaml.load(": re.compile(r"\byaml\.load\("),
    "yaml.unsafe_load": re.compile(r"\bunsafe_load\b"),
    "yaml Loader": re.compile(r"\b(Unsafe|Full)?Loader\b"),
    "eval(": re.compile(r"(?<![\w.])eval\("),
    "exec(": re.compile(r"(?<![\w.])exec\("),
    "pickle": re.compile(r"\b(c?pickle|shelve|marshal)\b"),
}


def test_package_source_uses_no_unsafe_deserialization():
    sources = sorted(PACKAGE_DIR.rglob("*.py"))
    assert len(sources) >= 5  # the package is really there
    offenders = []
    for path in sources:
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            code = line.split("#", 1)[0]
            for what, pattern in FORBIDDEN.items():
                if pattern.search(code):
                    offenders.append(f"{path.relative_to(PACKAGE_DIR.parent)}:{number}: {what}: {line.strip()}")
    assert not offenders, "\n".join(offenders)


def test_forbidden_patterns_do_detect_offenders():
    # the scan above must be able to fail
    assert FORBIDDEN["yaml.load("].search("spec = yaml.load(text)")
    assert not FORBIDDEN["yaml.load("].search("spec = yaml.safe_load(text)")
    assert FORBIDDEN["eval("].search("x = eval(s)")
    assert not FORBIDDEN["eval("].search("state = evaluate(robot, psi)")
    assert FORBIDDEN["exec("].search("exec(code)")
    assert FORBIDDEN["pickle"].search("import pickle")


# --------------------------------------------------------------------------- issue 12: model key, exact round trip

def _scaled_backbone_robot():
    """A tube whose E I no longer follows from its geometry (as calibration makes them)."""
    robot = load_preset()
    seg = robot.segments[0]
    primary = dataclasses.replace(seg.primary, bending_stiffness=seg.primary.bending_stiffness * (1.0 + 1e-13))
    return robot.with_segment_changes(0, primary=primary)


@pytest.mark.parametrize("make", [lambda: load_preset(), lambda: load_preset("one_segment"), _rich_robot,
                                  _scaled_backbone_robot])
def test_dict_round_trip_is_bit_exact_through_json(make):
    import json

    robot = make()
    again = robot_from_dict(json.loads(json.dumps(robot_to_dict(robot))), "json round trip")
    assert again.segments == robot.segments  # dataclass equality: every float bit for bit
    assert again.model == robot.model and again.name == robot.name
    for key in ("gravity", "load_cell_offsets"):
        assert getattr(again, key).tobytes() == getattr(robot, key).tobytes()
    assert again.nested_backbone_energy == robot.nested_backbone_energy


def test_model_key_defaults_to_constant_curvature_and_is_checked(tmp_path):
    assert load_preset().model == "constant_curvature"
    spec = copy.deepcopy(BASE)
    spec["model"] = "constant_curvature"
    assert robot_from_dict(spec).model == "constant_curvature"
    for bad in (3, "", "Not A Name"):
        spec["model"] = bad
        with pytest.raises(RobotDescriptionError) as info:
            robot_from_dict(spec, "m.yaml")
        assert "m.yaml" in str(info.value) and "model" in str(info.value)
    spec["model"] = "nosuch"  # a well-formed name: the registry rejects it where the model is looked up
    robot = robot_from_dict(spec)
    assert robot.model == "nosuch" and robot_from_dict(robot_to_dict(robot)).model == "nosuch"
    from contwrench_ros.estimation.estimator import estimate_wrench

    with pytest.raises(ValueError) as info:
        estimate_wrench(robot, np.full(robot.n_config, 1.0), np.zeros(robot.n_joints))
    assert "nosuch" in str(info.value) and "constant_curvature" in str(info.value)


def test_nested_backbone_energy_gives_both_models_one_bending_stiffness():
    """Issue 27: with nested_backbone_energy the CC energy (14) counts every backbone crossing a segment,
    primaries (concentric) and secondaries, as the rod's section derives them from the same backbones."""
    from contwrench_ros.models.cosserat import section_table

    own = load_preset()
    nested = own.replace(nested_backbone_energy=True)
    cc = [nested.ei_primary[k] + sum(3 * ei for _, ei in nested.bending_backbones[k]) for k in range(3)]
    rod = section_table(nested)[:, 0]
    assert np.allclose(cc, rod, rtol=1e-14)
    # the paper's (14): each segment's own four backbones only (segment 1: 3.50e-3 against 4.98e-3 N m^2)
    paper = 4 * own.segments[0].primary.bending_stiffness
    assert own.ei_primary[0] + sum(3 * ei for _, ei in own.bending_backbones[0]) == pytest.approx(paper, rel=1e-14)
    assert rod[0] / paper > 1.4


def test_load_cell_gains_are_read_checked_written_and_applied():
    spec = robot_to_dict(load_preset())
    spec["load_cell_offsets"] = [0.01] * 9
    spec["load_cell_gains"] = [1.0, 1.01, 0.99] * 3
    robot = robot_from_dict(spec)
    assert robot_to_dict(robot)["load_cell_gains"] == spec["load_cell_gains"]
    tau = np.arange(9.0)
    assert np.allclose(robot.corrected_joint_forces(tau), np.array(spec["load_cell_gains"]) * (tau - 0.01),
                       rtol=1e-15)
    assert "load_cell_gains" not in robot_to_dict(load_preset())   # default 1: not written
    for bad, why in (([1.0] * 8, "expected 9 values"), ([1.0] * 8 + [0.0], "must be > 0")):
        spec["load_cell_gains"] = bad
        with pytest.raises(RobotDescriptionError, match=f"load_cell_gains.*{why}"):
            robot_from_dict(spec)


def test_default_gains_follow_a_change_of_segments():
    robot = load_preset()
    single = robot.replace(segments=robot.segments[:1], load_cell_offsets=None)
    assert single.load_cell_gains.tolist() == [1.0, 1.0, 1.0]
    with pytest.raises(RobotDescriptionError, match="load_cell_gains"):
        robot.replace(load_cell_gains=np.full(9, 1.01)).replace(segments=robot.segments[:1],
                                                                 load_cell_offsets=None)


def test_friction_and_actuation_compliance_are_read_checked_written_and_applied():
    preset = load_preset()
    assert preset.friction_coefficient == 0.0 and not preset.has_actuation_compliance
    spec = robot_to_dict(preset)
    assert "friction_coefficient" not in spec and "actuation_compliance" not in spec   # defaults: not written
    spec["friction_coefficient"] = 0.08
    spec["actuation_compliance"] = 4e-5                     # one value for every line
    robot = robot_from_dict(spec)
    assert robot.actuation_compliance.tolist() == [4e-5] * 9
    assert robot_from_dict(robot_to_dict(robot)).friction_coefficient == 0.08
    per_line = [4e-5, 5e-5, 6e-5] * 3
    spec["actuation_compliance"] = per_line
    robot = robot_from_dict(spec)
    assert robot_to_dict(robot)["actuation_compliance"] == per_line
    tau = np.linspace(-30.0, 5.0, 9)
    q_path = np.linspace(-2e-3, 2e-3, 9)
    q_measured = robot.measured_joint_values(q_path, tau)
    # a pulled line (tau < 0) stretches: the encoder reads less than the path's change
    assert np.all((q_measured < q_path) == (tau < 0))
    assert np.allclose(robot.path_joint_values(q_measured, tau), q_path, rtol=0, atol=1e-18)
    for key, bad, why in (("friction_coefficient", -0.1, "must be >= 0"),
                          ("actuation_compliance", [1e-5] * 2, "expected 9 values"),
                          ("actuation_compliance", -1e-5, "finite and >= 0")):
        bad_spec = dict(spec, **{key: bad})
        with pytest.raises(RobotDescriptionError, match=f"{key}.*{why}"):
            robot_from_dict(bad_spec)


def test_configuration_source_is_read_checked_and_written():
    preset = load_preset()
    assert preset.configuration_source is None and "configuration_source" not in robot_to_dict(preset)
    spec = dict(robot_to_dict(preset), configuration_source="joint_positions")
    robot = robot_from_dict(spec)
    assert robot.configuration_source == "joint_positions"
    assert robot_to_dict(robot)["configuration_source"] == "joint_positions"
    for bad in ("encoders", 3):
        with pytest.raises(RobotDescriptionError, match="configuration_source"):
            robot_from_dict(dict(spec, configuration_source=bad))
