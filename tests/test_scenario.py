"""Scenario files: the issue's example works; bad input gets one clear message."""
import textwrap

import pytest

from twrctl.io.schema.scenario import ScenarioError, apply_override, load, read_raw, validate

EXAMPLE = textwrap.dedent("""\
    name: TWR EV3, freezing control, Model A, no saturation
    plant:
      system: twr          # twr | cartpole
      params: ev3          # preset; any field can be overridden
      motor: ev3-large     # ev3-large | maxon-ec60-48v | ...
    model: A               # A | B | C | AB for the twr
    controller:
      kind: freezing       # lqr | freezing (more later)
      Q: [20, 1, 1, 1, 5]  # diagonal, or a full matrix
      R: [10, 10]
    saturation:
      kind: none           # none | hard (soft later)
      vmax: 8.3            # volts; the motor's own limit if omitted
    initial:
      pitch: 30            # degrees
    simulation:
      dt: 1.0e-4
      duration: 10
      integrator: euler
    """)


@pytest.fixture
def example(tmp_path):
    p = tmp_path / "example.yaml"
    p.write_text(EXAMPLE)
    return p


def test_the_issue_example_loads_as_written(example):
    sc = load(example)
    assert sc.model.form == "A" and sc.controller.kind == "freezing"
    assert sc.initial.pitch == 30 and sc.simulation.conventions.gain_lag


def test_overrides_by_dotted_path(example):
    sc = load(example, ["initial.pitch=87.2", "plant.params.M=0.7", "model=AB",
                        "model.switch_angle=12"])
    assert sc.initial.pitch == 87.2
    assert sc.plant.params.model_extra["M"] == 0.7
    assert sc.model.form == "AB" and sc.model.switch_angle == 12


def test_units_on_angles(example):
    sc = load(example, ["initial.pitch=0.5 rad", "initial.pitch_rate=1 rad/s"])
    assert sc.initial.pitch == pytest.approx(28.6478897565)
    assert sc.initial.pitch_rate == pytest.approx(57.29577951)


BAD = [
    ("controller.Qx=1", "controller.Qx", "unknown field"),
    ("initial.pitch=abc", "initial.pitch", "expected an angle"),
    ("plant.params.M=-0.64", "plant.params.M", "must be > 0"),
    ("plant.params.mass=1", "plant.params.mass", "unknown field"),
    ("simulation.dt=0", "simulation.dt", "must be > 0"),
    ("simulation.duration=0.5", "simulation.duration", "settling window"),
    ("model=D", "model.form", "'A', 'B', 'C', 'AB'"),
    ("controller.Q=[20, 1, 1, -1, 5]", "controller.Q", "positive semi-definite"),
    ("controller.R=[10, 0]", "controller.R", "positive definite"),
    ("controller.R=[10]", "controller.R", "expected 2 diagonal entries"),
    ("controller.kind=pid", "controller.kind", "lqr"),
    ("plant.motor=ev4", "plant.motor.preset", "unknown motor"),
    ("saturation.vmax=-3", "saturation.vmax", "must be > 0"),
    # a field whose name begins like a pydantic type tag ("int...") is still named
    ("simulation.integrator=rk9", "simulation.integrator:", "'euler' or 'rk4'"),
]


@pytest.mark.parametrize("override,field,words", BAD)
def test_bad_input_names_file_field_and_expectation(example, override, field, words):
    with pytest.raises(ScenarioError) as exc:
        load(example, [override])
    msg = str(exc.value)
    assert str(example) in msg
    assert field in msg, msg
    assert words in msg, msg


def test_missing_required_field(example):
    raw = read_raw(example)
    del raw["initial"]
    with pytest.raises(ScenarioError, match="initial: required field is missing"):
        validate(raw, source="x.yaml")


def test_not_yaml_and_missing_file(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("name: [unclosed\n")
    with pytest.raises(ScenarioError, match="not valid YAML at line"):
        load(p)
    with pytest.raises(ScenarioError, match="file not found"):
        load(tmp_path / "nope.yaml")


def test_override_syntax_errors(example):
    with pytest.raises(ScenarioError, match="expected path=value"):
        apply_override(read_raw(example), "initial.pitch")
    with pytest.raises(ScenarioError, match="not a mapping"):
        apply_override(read_raw(example), "name.x=1")
