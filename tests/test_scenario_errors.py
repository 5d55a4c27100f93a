"""Bad input gets a clear, located error; everything is reported at once; no bare tracebacks."""
import re
import textwrap

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cosim.errors import ScenarioError
from cosim.engine.scenario import parse_scenario_text

BASE = open("scenarios/hump_first_order.yaml").read()


def load(text, name="s.yaml"):
    return parse_scenario_text(textwrap.dedent(text), name=name)


def problems(text):
    with pytest.raises(ScenarioError) as ei:
        load(text)
    return [str(p) for p in ei.value.problems]


def test_the_shipped_scenario_loads():
    s = load(BASE)
    assert s.experiment.n_steps == 80000 and len(s.connections) == 7
    assert s.experiment.step_multiples == {"road": 10}


def test_malformed_yaml_names_the_line():
    with pytest.raises(ScenarioError, match=r"s.yaml:3: malformed YAML"):
        load("components:\n  a: {fmu: Road\nexperiment: {stop: 1, step: 0.1}\n")


def test_unknown_fmu():
    line = next(i for i, t in enumerate(BASE.splitlines(), 1) if "fmu: Road" in t)
    with pytest.raises(ScenarioError, match=rf"scenario has 1 problem:\n  s.yaml:{line}: road: unknown FMU 'Rode'"):
        load(BASE.replace("fmu: Road", "fmu: Rode"))


def test_unknown_variable_with_suggestion():
    with pytest.raises(ScenarioError, match=r"s.yaml:\d+: vehicle.z_rod: unknown variable 'z_rod' of FMU QuarterTruck.fmu \(did you mean z_road\?\)"):
        load(BASE.replace("road.z -> vehicle.z_road", "road.z -> vehicle.z_rod"))


def test_wrong_causality():
    with pytest.raises(ScenarioError, match=r"wrong causality: a connection must end at an input, vehicle.q is output"):
        load(BASE.replace("road.z -> vehicle.z_road", "road.z -> vehicle.q"))


def test_wrong_type():
    with pytest.raises(ScenarioError, match=r"road.profile: profile is String \[\w*\], got a list of 2 values"):
        load(BASE.replace("profile: hump", "profile: [1, 2]"))


def test_mismatched_units_in_a_parameter():
    with pytest.raises(ScenarioError, match=r"road.speed: mismatched units: speed is in m/s, got '20 kg'"):
        load(BASE.replace("speed: 20 km/h, seed", "speed: 20 kg, seed"))


def test_unit_conversion_of_a_parameter():
    s = load(BASE)
    (pv,) = [p for p in s.components["road"].params if p.var.name == "speed"]
    assert pv.value == pytest.approx(20 / 3.6)


def test_mismatched_units_in_a_connection():
    with pytest.raises(ScenarioError, match=r"mismatched units: damper.F \[N\] -> vehicle.z_road \[m\]"):
        load(BASE.replace("road.z -> vehicle.z_road", "damper.F -> vehicle.z_road").replace(
            "  - damper.F -> vehicle.F_d\n", "  - road.z -> vehicle.F_d\n"))


def test_unconnected_input():
    with pytest.raises(ScenarioError, match=r"unconnected input damper.q: connect it or give it a value"):
        load(BASE.replace("  - vehicle.q -> damper.q\n", ""))


def test_step_must_divide_the_interval():
    with pytest.raises(ScenarioError, match=r"experiment.step: step 0.0003 s does not divide the interval \[0.0, 8.0\] s"):
        load(BASE.replace("step: 0.0001", "step: 0.0003"))


def test_schema_errors_are_located():
    with pytest.raises(ScenarioError, match=r"s.yaml:\d+: experiment.stp: Extra inputs are not permitted"):
        load(BASE.replace("stop: 8", "stp: 8"))


def test_every_problem_is_reported_at_once():
    bad = (BASE.replace("fmu: Road", "fmu: Rode").replace("vehicle.v -> damper.v", "vehicle.vv -> damper.v")
           .replace("step: 0.0001, algorithm", "step: 0.0003, algorithm").replace("valve: first_order", "valve: 7"))
    ps = problems(bad)
    text = "\n".join(ps)
    for frag in ("unknown FMU 'Rode'", "unknown variable 'vv'", "does not divide", "valve is String, got int 7"):
        assert frag in text, text
    assert all(re.match(r"s.yaml:\d+: ", p) for p in ps)


def test_metric_on_unrecorded_signal():
    with pytest.raises(ScenarioError, match=r"metric signal vehicle.a_s is not recorded"):
        load(BASE.replace("rms_a_d: {kind: rms, signal: vehicle.a_d}", "rms_a_d: {kind: rms, signal: vehicle.a_s}"))


def test_expectation_on_undefined_metric():
    with pytest.raises(ScenarioError, match=r"expect.nope: expectation on undefined metric 'nope'"):
        load(BASE + "  nope: {max: 1}\n")


# ---------------------------------------------------------------- property-based

LINES = BASE.splitlines()
TOKENS = ["", ":", "-", "{", "}", "[", "]", "->", "0", "-1", "1e9", "nan", "abc", "road.z", "x.y", "  ", "\t", "'", '"',
          "fmu: X", "step: 0", "stop: -1", "null", "[1, 2]", "{a: 1}", "km/h", "5 kg"]


@st.composite
def mutated(draw):
    lines = list(LINES)
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(lines) - 1))
        op = draw(st.sampled_from(["delete", "dup", "token", "swap"]))
        if op == "delete":
            del lines[i]
        elif op == "dup":
            lines.insert(i, lines[i])
        elif op == "swap":
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        else:
            line = lines[i]
            pos = draw(st.integers(0, len(line)))
            cut = draw(st.integers(0, 6))
            lines[i] = line[:pos] + draw(st.sampled_from(TOKENS)) + line[pos + cut:]
        if not lines:
            lines = [""]
    return "\n".join(lines) + "\n"


@settings(max_examples=150, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_mutated_scenarios_give_located_errors_only(text):
    """Whatever the mutation: a valid Scenario, or a ScenarioError whose problems all carry the file."""
    try:
        load(text)
    except ScenarioError as exc:
        assert exc.problems
        for p in exc.problems:
            assert p.file == "s.yaml" and p.message
