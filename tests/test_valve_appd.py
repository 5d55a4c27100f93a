"""App. D valve: the study's own cells, identified from step tests; the empty-cell, outlier and schedule rules."""
import math
import statistics

import numpy as np
import pytest

from conftest import shared_dir
from cosim.workflows.identify import fit_valve
from models.damper import ControllableDamper, DamperParams
from models.valve import ValveParams, step_response
from models.valve_appd import (APPENDIX_D, CELLS, DATA_FILE, DIRECTIONS, FILLED, MARKS, OUTLIER, SWITCHES, V_APPD,
                               AppendixDValve, appendix_d_table, cells_at, classify_switch, fill_blanks, load_table,
                               schedule)

#: the control voltages of the study's step tests [V]: soft, medium, hard
VOLTS = {"S": 0.5, "M": 2.0, "H": 3.235}
H = 1e-4  # [s] sample of the step tests (dead times to 0.5 ms need a finer grid than 1 ms)


def damper_step_test(switch, v, valve=None):
    """Voltage step ``switch`` at constant stroke velocity ``v`` through the damper; ``(t, y, valve)``.

    ``y = (F - F_before) / (F_after - F_before)``, the valve setting's step response, as the
    study's tests measured it (force at constant velocity). ``t`` starts at the switch.
    """
    u0, u1 = VOLTS[switch[0]], VOLTS[switch[1]]
    d = ControllableDamper(DamperParams(valve=ValveParams.preset("appendix_d")))
    if valve is not None:
        d.valve = valve
    d.reset(u0, v, 0.2)
    F0 = d.F
    end = ControllableDamper(DamperParams())
    end.reset(u1, v, 0.2)
    F1 = end.F
    tau, _, td = schedule(switch, v, d.valve.table)
    n = int(math.ceil((td + 15.0 * tau) / H))
    F = [F0] + [d.step(v, 0.2, u1, H) for _ in range(n)]
    assert d.valve.switch == switch  # the valve classified the step as the cell's switch
    return H * np.arange(n + 1), (np.array(F) - F0) / (F1 - F0), d.valve


def identified(switch, v, valve=None):
    t, y, _ = damper_step_test(switch, v, valve)
    return fit_valve(t, y).values


def _within(fit, tau, zeta, td):
    return (abs(fit["tau"] - tau) <= 0.1 * tau and abs(fit["zeta"] - zeta) <= 0.1 * zeta
            and abs(fit["t_d"] - td) <= 0.0005)


FILLED_CELLS = [c for c in CELLS if c.filled]


def _id(c):
    return f"{c.v}-{c.stroke}-{c.switch}"


# -- the data ------------------------------------------------------------------------------
def test_the_packaged_table_is_the_shared_copy():
    """models/data/appendix_d.csv is the project's transcription, unchanged."""
    assert DATA_FILE.read_bytes() == (shared_dir() / "data" / "appendix_d.csv").read_bytes()


def test_table_shape_and_spot_cells_as_printed():
    assert V_APPD == (0.052, 0.13, 0.26, 0.52, 1.0)
    assert len(CELLS) == 60 and len(FILLED_CELLS) == 56
    assert set(APPENDIX_D) == {(s, d) for s in SWITCHES for d in DIRECTIONS}
    # the four cells without a fit
    empty = {(c.v, c.stroke, c.switch) for c in CELLS if not c.filled}
    assert empty == {(0.13, "compression", "HM"), (0.13, "rebound", "HM"), (1.0, "compression", "MH"),
                     (1.0, "rebound", "MH")}
    # spot cells, read off the study's table
    assert tuple(c[4] for c in APPENDIX_D[("SH", "rebound")]) == (0.005, 0.6, 0.021)  # the longest dead time
    assert tuple(c[0] for c in APPENDIX_D[("SH", "rebound")]) == (0.016, 0.8, 0.002)  # the slowest tau but one
    assert APPENDIX_D[("MS", "rebound")][0][1] == 0.035  # the outlier, as printed
    assert tuple(c[0] for c in APPENDIX_D[("HM", "compression")]) == (0.0037, 0.33, 0.0)  # the lowest zeta
    # the check of the reading: the mean of the 56 printed zeta values is the nominal preset's
    assert statistics.mean(c.zeta for c in FILLED_CELLS) == pytest.approx(0.6266, abs=5e-5)


def test_footnotes_are_carried_as_data():
    marked = {(c.v, c.stroke, c.switch): c.mark for c in CELLS if c.mark}
    assert marked == {(0.052, "rebound", "HM"): "offset", (0.052, "rebound", "MS"): "offset",
                      (0.052, "rebound", "MH"): "rough", (0.052, "rebound", "SM"): "rough",
                      (0.52, "rebound", "SM"): "rough", (1.0, "rebound", "HS"): "first_order_like"}
    assert MARKS[("HS", "rebound")] == (None, None, None, None, "first_order_like")
    # the cells behind a scheduled value, with their footnotes and weights
    (cell, w), = cells_at("HS", -1.3)
    assert (cell.mark, w) == ("first_order_like", 1.0)
    pair = cells_at("SM", -0.39)  # half way between 0.26 and 0.52 m/s
    assert [(c.v, c.mark) for c, _ in pair] == [(0.26, None), (0.52, "rough")]
    assert [w for _, w in pair] == pytest.approx([0.5, 0.5], rel=1e-12)


# -- every filled cell from a step test -----------------------------------------------------
@pytest.mark.parametrize("cell", [c for c in FILLED_CELLS if (c.switch, c.stroke, c.v) != OUTLIER[:3]], ids=_id)
def test_step_test_reproduces_the_cell(cell):
    """The damper's force step at the cell's velocity and switch, fitted with [42] (least squares [44]):
    tau and zeta within 10 %, t_d within 0.5 ms of the printed cell (the issue's acceptance)."""
    v = cell.v if cell.stroke == "compression" else -cell.v
    fit = identified(cell.switch, v)
    assert _within(fit, cell.tau, cell.zeta, cell.t_d), (fit, cell)


def test_the_outlier_cell_is_reproduced_as_printed_on_request_and_interpolated_by_default():
    sw, stroke, v, _ = OUTLIER
    cell = next(c for c in CELLS if (c.switch, c.stroke, c.v) == (sw, stroke, v))
    assert cell.tau == 0.035
    printed = identified(sw, -v, AppendixDValve(outlier="as_printed"))
    assert _within(printed, cell.tau, cell.zeta, cell.t_d), printed
    # default: tau is the empty-cell rule's value in the row (linear in |v| between 4.0 and 3.5 ms);
    # zeta and t_d stay as printed
    tau_rule = 0.004 + (0.13 - 0.052) / (0.26 - 0.052) * (0.0035 - 0.004)
    assert schedule(sw, -v) == pytest.approx((tau_rule, 0.6, 0.0), rel=1e-12)
    default = identified(sw, -v)
    assert _within(default, tau_rule, cell.zeta, cell.t_d), default
    assert default["tau"] < 0.2 * cell.tau
    with pytest.raises(ValueError, match="outlier: must be one of interpolate, as_printed, got 'drop'"):
        AppendixDValve(outlier="drop")
    with pytest.raises(ValueError, match="outlier: must be one of interpolate, as_printed, got 'drop'"):
        appendix_d_table("drop")


# -- the empty-cell rule and the velocity schedule -------------------------------------------
def test_empty_cells_follow_the_documented_rule():
    """Interior (0.13 m/s): linear in |v| within the row; at the end of the range (1.0 m/s): the row's 0.52 cell."""
    w = (0.13 - 0.052) / (0.26 - 0.052)
    for stroke, sgn in (("compression", 1.0), ("rebound", -1.0)):
        row = APPENDIX_D[("HM", stroke)]
        want = tuple(c[0] + w * (c[2] - c[0]) for c in row)
        assert FILLED[("HM", stroke)][0][1] == pytest.approx(want[0], rel=1e-12)
        assert schedule("HM", sgn * 0.13) == pytest.approx(want, rel=1e-12)
        assert schedule("HM", sgn * 0.13)[1] > 0.3  # the printed zeta = 0 of the empty cell is not used
        mh = APPENDIX_D[("MH", stroke)]
        assert schedule("MH", sgn * 1.0) == tuple(c[3] for c in mh)
        assert schedule("MH", sgn * 0.8) == tuple(c[3] for c in mh)  # flat between 0.52 and 1.0 m/s
        # and a step test at the empty cells gives the rule's values
        assert _within(identified("HM", sgn * 0.13), *want)
        assert _within(identified("MH", sgn * 1.0), *(c[3] for c in mh))
    assert schedule("MH", 0.8) == (0.0028, 0.6, 0.002)  # compression, the 0.52 m/s cell
    assert schedule("HM", 0.13) == pytest.approx((0.0034375, 0.43125, 0.0), rel=1e-12)


def test_fill_blanks_on_a_given_table():
    tab = dict(APPENDIX_D)
    tau, zeta, td = tab[("SH", "compression")]
    tab[("SH", "compression")] = ((None, tau[1], None, tau[3], None), zeta, td)
    got = fill_blanks(tab)[("SH", "compression")][0]
    w = (0.26 - 0.13) / (0.52 - 0.13)
    assert got == pytest.approx((tau[1], tau[1], tau[1] + w * (tau[3] - tau[1]), tau[3], tau[3]), rel=1e-12)
    tab[("SH", "compression")] = ((None,) * 5, zeta, td)
    with pytest.raises(ValueError, match=r"row \('SH', 'compression'\) column 0 has no value at all"):
        fill_blanks(tab)


def test_schedule_is_linear_in_speed_and_clamped():
    tau, zeta, td = APPENDIX_D[("SH", "rebound")]
    assert schedule("SH", -0.26) == (tau[2], zeta[2], td[2])  # a cell, rebound for v < 0
    assert schedule("SH", 0.26) == tuple(c[2] for c in APPENDIX_D[("SH", "compression")])
    assert schedule("SH", -0.01) == (tau[0], zeta[0], td[0])  # clamped below 0.052
    assert schedule("SH", -3.0) == (tau[4], zeta[4], td[4])  # clamped above 1.0
    got = schedule("SH", -0.76)  # half way between 0.52 and 1.0 m/s, linear in |v|
    for g, c in zip(got, (tau, zeta, td)):
        assert g == pytest.approx(0.5 * (c[3] + c[4]), rel=1e-12)
    assert got[2] == pytest.approx(0.011, rel=1e-12)
    with pytest.raises(ValueError, match="switch: must be one of .*got 'XY'"):
        schedule("XY", 0.1)


@pytest.mark.parametrize("a,b,want", [(0.0, 1.0, "SH"), (1.0, 0.0, "HS"), (0.6, 1.0, "MH"), (1.0, 0.6, "HM"),
                                      (0.6, 0.0, "MS"), (0.0, 0.6, "SM"), (0.0, 0.2, "SM"), (0.95, 1.0, "MH"),
                                      (0.1, 0.0, "MS"), (0.62, 0.5, "MS"), (0.15, 0.85, "SH")])
def test_switch_direction_from_the_sign_of_the_change(a, b, want):
    assert classify_switch(a, b) == want


@pytest.mark.parametrize("sw,v,u0,u1", [("SH", 0.39, 0.0, 1.0), ("HS", -0.52, 1.0, 0.0), ("MH", 0.13, 0.6, 1.0),
                                        ("SM", -0.7, 0.0, 0.6)])
@pytest.mark.parametrize("h", [1e-3, 1e-4])
def test_step_response_is_the_analytic_second_order_with_dead_time(sw, v, u0, u1, h):
    """At a fixed operating point a command step gives [42]'s closed form, the dead time not a step multiple."""
    tau, zeta, td = schedule(sw, v)
    valve = AppendixDValve()
    valve.v = v
    valve.reset(u0)
    n = int(round(0.08 / h))
    f = [valve.step(u1, h) for _ in range(n)]
    assert valve.switch == sw and valve.t_d == td
    t = h * np.arange(1, n + 1)
    want = u0 + step_response(ValveParams("second_order", tau, zeta, td), t, u1 - u0)
    np.testing.assert_allclose(f, want, atol=1e-12)


def test_dead_time_change_is_a_transport_delay():
    """Compression S->H: t_d is 3 ms at 0.052 m/s and 9.5 ms at 1.0 m/s; the read never runs backwards."""
    v = AppendixDValve()
    v.v = 0.052
    v.reset(0.0)
    out = [v.step(1.0, 1e-3) for _ in range(2)]  # the command steps at t = 0; after 2 ms nothing has arrived
    v.v = 1.0  # the dead time grows to 9.5 ms: the valve holds the input it has, the step arrives at 9.5 ms
    out += [v.step(1.0, 1e-3) for _ in range(60)]
    assert v.t_d == 0.0095
    assert all(x == 0.0 for x in out[:9]) and out[9] > 0.0
    assert out[-1] == pytest.approx(1.0, abs=0.01)


# -- the CSV reader ------------------------------------------------------------------------
def _csv(tmp_path, edit):
    lines = DATA_FILE.read_text().splitlines()
    lines = edit(lines)
    p = tmp_path / "appendix_d.csv"
    p.write_text("\n".join(lines) + "\n")
    return p


@pytest.mark.parametrize("edit,msg", [
    (lambda L: L[:1] + [L[1].replace("0.6,0.001", "1.2,0.001")] + L[2:],
     r"appendix_d.csv:2: zeta: must be in \(0, 1\) \(under-damped \[42\]\), got 1.2"),
    (lambda L: L[:2] + [L[2].replace("S->H", "S->X")] + L[3:], r"appendix_d.csv:3: switch: must be one of .*got 'S->X'"),
    (lambda L: L[:2] + [L[2].replace("0.010,0.65,0.003", "0.010,,0.003")] + L[3:],
     r"appendix_d.csv:3: tau_s, zeta, t_d_s: give all three or none"),
    (lambda L: L[:2] + [L[2].replace(",,", ",smooth,", 1)] + L[3:], r"appendix_d.csv:3: mark: must be empty or one of"),
    (lambda L: L[:2] + [L[1]] + L[3:], r"appendix_d.csv:3: cell 0.052 m/s compression H->S repeats line 2"),
    (lambda L: L[:-1], r"appendix_d.csv: cell 1.0 m/s rebound S->M is missing"),
    (lambda L: L[:2] + [L[2].replace("0.010", "1e-2x")] + L[3:], r"appendix_d.csv:3: tau_s: must be a number, got '1e-2x'"),
])
def test_a_broken_table_is_named_by_line_and_column(tmp_path, edit, msg):
    with pytest.raises(ValueError, match=msg):
        load_table(_csv(tmp_path, edit))
    assert load_table(DATA_FILE) == (V_APPD, CELLS)
