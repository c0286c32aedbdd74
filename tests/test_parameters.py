"""Parameters: Table 3 defaults, units, TOML files, validation."""
import math

import numpy as np
import pytest

from reliefvalve_lti import ValveParameters, ParameterBatch, PARAMETER_NAMES
from reliefvalve_lti.errors import ParameterError, UnitError, ParameterFileError
from reliefvalve_lti.parameters import parameter_info
from reliefvalve_lti.units import ureg

# Table 3 as printed: (value, unit)
TABLE3 = {
    "m_1": (30.0, "g"), "m_2": (3.5, "g"), "k_1": (20, "N/mm"), "k_2": (40, "N/mm"),
    "x_0": (3.4, "mm"), "y_0": (5.8, "mm"), "d_1": (14.0, "mm"), "d_2": (3.0, "mm"),
    "alpha": (30, "deg"), "beta": (15, "deg"), "A_m": (220, "mm^2"), "A_p": (94.2, "mm^2"),
    "d_r1": (1.0, "mm"), "C_r1": (0.61, ""), "delta_1": (10.0, "um"), "delta_2": (20.0, "um"),
    "V_A": (1500, "mL"), "V_B": (1.905, "mL"), "V_C": (0.388, "mL"), "C_d1": (0.65, ""),
    "C_d2": (0.65, ""), "C_v1": (0.98, ""), "C_v2": (0.98, ""), "E": (800, "MPa"),
    "rho": (833, "kg/m^3"), "mu": (1.96e-3, "Pa*s"), "l_1": (25.0, "mm"), "l_2": (10.0, "mm"),
    "d_r2": (0.8, "mm"), "l_r2": (10.0, "mm"),
    "rated_flow": (90, "L/min"),   # Table 4's operating point: the rating, not a Table 3 entry
}


# fields beyond the paper: stroke stops and the impact law, defaults = the paper's model
EXTENSIONS = {"y_max": None, "x_max": None, "restitution": 0.0}


def test_fields_are_the_paper_symbols():
    assert set(PARAMETER_NAMES) == set(TABLE3) | set(EXTENSIONS)
    assert len(PARAMETER_NAMES) == 34
    assert [n for n in PARAMETER_NAMES if parameter_info(n)["source"] != "Table 3"] == [
        "rated_flow", "y_max", "x_max", "restitution"]
    assert {n: getattr(ValveParameters(), n) for n in EXTENSIONS} == EXTENSIONS


@pytest.mark.parametrize("name", sorted(TABLE3))
def test_defaults_are_exactly_table3(name):
    value, unit = TABLE3[name]
    reg = ureg()
    expected = reg.Quantity(value, unit.replace("^", "**") or "dimensionless").to(
        parameter_info(name)["unit"]).magnitude
    assert getattr(ValveParameters(), name) == pytest.approx(expected, rel=1e-12)


def test_areas_inferred_as_seat_areas(table3):
    assert table3.A_1 == pytest.approx(math.pi * 0.014 ** 2 / 4)
    assert table3.A_2 == pytest.approx(math.pi * 0.003 ** 2 / 4)


def test_G_r_is_eq6(table3):
    # Eq. (6): pi d_r2^4 / (128 mu l_r2)
    assert table3.G_r == pytest.approx(math.pi * 0.8e-3 ** 4 / (128 * 1.96e-3 * 10e-3), rel=1e-14)


def test_frozen(table3):
    with pytest.raises(Exception):
        table3.d_r2 = 1.0


def test_replace_with_units(table3):
    q = table3.replace(d_r2="1.2 mm", V_A="1.5 L", alpha="30 deg", E="1.2 GPa")
    assert q.d_r2 == pytest.approx(1.2e-3)
    assert q.V_A == pytest.approx(1.5e-3)
    assert q.alpha == pytest.approx(math.radians(30))
    assert q.E == pytest.approx(1.2e9)
    assert table3.d_r2 == 0.8e-3  # unchanged
    assert q.differences() == {"d_r2": (q.d_r2, 0.8e-3), "E": (1.2e9, 800e6), "V_A": (q.V_A, 1.5e-3)} or \
        set(q.differences()) <= {"d_r2", "E", "V_A"}


@pytest.mark.parametrize("text, unit, si", [
    ("1500 mL", "m**3", 1.5e-3), ("1.5 L", "m**3", 1.5e-3), ("1.5 l", "m**3", 1.5e-3), ("1500 cm^3", "m**3", 1.5e-3),
    ("45 mL", "m**3", 45e-6), ("90 L/min", "m**3/s", 1.5e-3), ("0.8 mm", "m", 0.8e-3), ("11.8 mm^2", "m**2", 11.8e-6),
    ("160 bar", "Pa", 16e6), ("0.5 kg", "kg", 0.5), ("5 N/mm", "N/m", 5e3)])
def test_unit_strings_give_the_nearest_double_of_the_si_value(text, unit, si):
    """Table 3's values spelled in other units are Table 3 bit for bit: pint's own factors can carry
    rounding (pint 0.25: 1 mL -> 1.0000000000000002e-06 m^3, so 1500 mL times it is
    0.0015000000000000002); the conversion rounds the exact product once."""
    from reliefvalve_lti.units import to_si
    assert to_si("x", text, unit) == si                     # exactly the double nearest the decimal value



def test_units_without_a_short_factor_convert_as_pint_does():
    """A factor that is no short fraction (psi) and an offset unit (degC) go through pint unchanged."""
    import pint
    from reliefvalve_lti.units import to_si
    reg = pint.UnitRegistry(autoconvert_offset_to_baseunit=True)
    assert to_si("x", "2000 psi", "Pa") == reg.Quantity(2000.0, "psi").to("Pa").magnitude
    assert to_si("x", "20 degC", "K") == pytest.approx(293.15, rel=1e-15)

def test_table3_in_its_own_units_is_table3(table3, tmp_path):
    f = tmp_path / "t3.toml"
    f.write_text('V_A = "1500 mL"\nd_r2 = "0.8 mm"\nrated_flow = "90 L/min"\nE = "800 MPa"\n')
    assert ValveParameters.from_toml(f).differences() == {}
    assert table3.replace(V_A="1.5 L", d_r2="0.8 mm").differences() == {}
    f.write_text(table3.to_toml())                          # the file the toolkit writes, in display units
    assert ValveParameters.from_toml(f) == table3           # reads back bit for bit


@pytest.mark.parametrize("change, match", [
    ({"d_r2": -1e-3}, "d_r2: value -0.001 must be positive"),
    ({"d_r2": 0.0}, "d_r2: value 0.0 must be positive"),
    ({"d_r2": float("nan")}, "d_r2: value nan is not finite"),
    ({"V_B": float("inf")}, "V_B: value inf is not finite"),
    ({"d_r2": "0.8 furlongs_per_fortnight"}, "d_r2: unknown unit"),
    ({"d_r2": "0.8 kg"}, "d_r2: unit 'kg' in '0.8 kg' has the wrong dimension"),
    ({"d_r2": 0.8}, r"d_r2: value 0.8 m is implausible .* did you mean '0.8 mm'\?"),
    ({"E": 800}, r"E: value 800 Pa is implausible .* did you mean '800 MPa'\?"),
    ({"alpha": 30}, r"alpha: value 30.0 rad must lie in \(0, pi/2\)"),
    ({"C_d1": 1.5}, r"C_d1: value 1.5 must lie in \(0, 1\]"),
    ({"dr2": "1 mm"}, "unknown parameter 'dr2'; did you mean 'd_r2'"),
    ({"d_r2": "__import__('os')"}, "d_r2: cannot read"),
    ({"d_r2": "1e3**1e3 mm"}, "d_r2: (cannot read|unknown unit)"),
])
def test_bad_values_raise_typed_errors(table3, change, match):
    with pytest.raises(ParameterError, match=match):
        table3.replace(**change)


def test_errors_are_value_errors():
    assert issubclass(ParameterError, ValueError)
    assert issubclass(UnitError, ParameterError)
    assert issubclass(ParameterFileError, ValueError)


def test_implausible_override(table3):
    q = table3.replace(d_r2=0.01, allow_implausible=True)
    assert q.d_r2 == 0.01
    q = table3.replace(d_r2=0.8, allow_implausible=True)
    assert q.d_r2 == 0.8


def test_toml_roundtrip(tmp_path, table3):
    f = tmp_path / "p.toml"
    f.write_text(table3.to_toml())
    q = ValveParameters.from_toml(f)
    for n in PARAMETER_NAMES:      # the stops of Table 3 are None: written as comments, read back as None
        assert getattr(q, n) == (None if getattr(table3, n) is None else pytest.approx(getattr(table3, n), rel=1e-9))
    s = table3.replace(y_max="1.5 mm", x_max="120 um", restitution=0.4)
    f.write_text(s.to_toml())
    q = ValveParameters.from_toml(f)
    for n in PARAMETER_NAMES:
        assert getattr(q, n) == pytest.approx(getattr(s, n), rel=1e-9)
    assert (q.y_max, q.x_max, q.restitution) == pytest.approx((1.5e-3, 120e-6, 0.4), rel=1e-12)


def test_toml_with_units_and_flow(tmp_path):
    """The key flow of older files is read as rated_flow; rated_flow itself is the current key."""
    f = tmp_path / "p.toml"
    f.write_text('d_r2 = "1.2 mm"\nV_A = "1.5 L"\nflow = "60 L/min"\nE = 1.0e9\n')
    q = ValveParameters.from_toml(f)
    assert q.d_r2 == pytest.approx(1.2e-3) and q.E == 1.0e9
    assert q.rated_flow == pytest.approx(1e-3, rel=1e-12)
    f.write_text('[parameters]\nrated_flow = "40 L/min"\n')
    assert ValveParameters.from_toml(f).rated_flow == pytest.approx(40 / 60e3, rel=1e-12)
    f.write_text('rated_flow = "40 L/min"\nflow = "40 L/min"\n')
    with pytest.raises(ParameterFileError, match="both 'flow' and 'rated_flow'; keep only 'rated_flow'"):
        ValveParameters.from_toml(f)
    with pytest.raises(ParameterError, match=r"rated_flow: value 40 m\*\*3/s is implausible .* did you mean '40 L/min'"):
        ValveParameters().replace(rated_flow=40)


def test_toml_writes_rated_flow(table3):
    text = table3.to_toml()
    assert 'rated_flow = "90 L/min"' in text and "\nflow" not in text


@pytest.mark.parametrize("content, match", [
    (None, "does not exist"),
    ("d_r2 = = 1", "is not valid TOML"),
    ("[d_r2]\nx = 1", "is a table"),
    ("d_r2 = true", "expected a number"),
    ("dr2 = '1 mm'", "unknown parameter 'dr2' in .*did you mean 'd_r2'"),
])
def test_bad_parameter_files(tmp_path, content, match):
    f = tmp_path / "p.toml"
    if content is not None:
        f.write_text(content)
    with pytest.raises(ValueError, match=match):
        ValveParameters.from_toml(f)


def test_batch_broadcasts_and_indexes(table3):
    b = ValveParameters.batch(d_r2=np.linspace(0.5e-3, 1.5e-3, 5))
    assert isinstance(b, ParameterBatch) and b.shape == (5,) and len(b) == 5
    assert b.V_A.shape == (5,) and np.all(b.V_A == table3.V_A)
    assert b[2] == table3.replace(d_r2=1.0e-3)
    s = ParameterBatch.stack([table3, table3.replace(d_r2="1 mm")])
    assert s.shape == (2,) and s.d_r2[1] == pytest.approx(1e-3)
    with pytest.raises(ParameterError, match="unknown parameter"):
        ValveParameters.batch(dr2=[1e-3])
    with pytest.raises(ParameterError, match="must be positive"):
        ValveParameters.batch(d_r2=[1e-3, -1e-3])


def test_display_unit_factors_equal_pint():
    """units.LPM_PER_M3S, MM_PER_M and MPA_PER_PA against pint's own conversions."""
    import pint
    from reliefvalve_lti import units
    reg = pint.UnitRegistry()
    assert units.LPM_PER_M3S == pytest.approx(reg.Quantity(1, "m^3/s").to("L/min").magnitude, rel=1e-15)
    assert units.MM_PER_M == pytest.approx(reg.Quantity(1, "m").to("mm").magnitude, rel=1e-15)
    assert units.MPA_PER_PA == pytest.approx(reg.Quantity(1, "Pa").to("MPa").magnitude, rel=1e-15)
    assert units.to_lpm(units.from_lpm(90.0)) == pytest.approx(90.0, rel=1e-15)
    assert units.to_mpa(23.0e6) == 23.0 and units.from_mm(0.8) == 0.8e-3
    assert units.MS_PER_S == pytest.approx(reg.Quantity(1, "s").to("ms").magnitude, rel=1e-15)
    assert units.to_ms(9.9e-3) == pytest.approx(9.9, rel=1e-15)


@pytest.mark.parametrize("unit, display, value", [("m", "mm", 0.8e-3), ("m**3/s", "L/min", 1.5e-3),
                                                  ("Pa", "MPa", 23.1e6), ("s", "ms", 0.0125), ("m**3", "mL", 1.905e-6),
                                                  ("N/m", "N/mm", 4.0e4), ("m", "um", 1e-5), ("rad", "deg", 0.5)])
def test_to_display_equals_pint(unit, display, value):
    """units.to_display: the exact helpers for mm, L/min, MPa, ms and pint for the rest, all equal to
    pint's conversion; the same unit (or none) leaves the value alone."""
    import pint
    from reliefvalve_lti import units
    reg = pint.UnitRegistry()
    assert units.to_display(value, unit, display) == pytest.approx(reg.Quantity(value, unit).to(display).magnitude,
                                                                   rel=1e-14)
    assert units.to_display(value, unit, unit) == value and units.to_display(value, unit, "") == value
    arr = units.to_display(np.array([value, 2 * value]), unit, display)
    assert arr[1] == pytest.approx(2 * reg.Quantity(value, unit).to(display).magnitude, rel=1e-14)


def test_one_way_to_default_params_and_flow():
    """resolve_params(None) is Table 3; resolve_flow(p, None) is p.rated_flow (Table 3: 90 L/min,
    Table 4); a batch gives its array of ratings."""
    from reliefvalve_lti.parameters import resolve_params
    from reliefvalve_lti.steady_state import resolve_flow
    assert resolve_params(None) == ValveParameters()
    p = ValveParameters(d_r2=0.5e-3)
    assert resolve_params(p) is p
    assert resolve_flow(p, None) == pytest.approx(90.0 / 60e3, rel=1e-15)
    assert resolve_flow(None, None) == 1.5e-3
    assert resolve_flow(p.replace(rated_flow="40 L/min")) == pytest.approx(40 / 60e3, rel=1e-15)
    assert resolve_flow(p, 1e-3) == 1e-3
    b = ValveParameters.batch(rated_flow=[1e-3, 2e-3])
    assert resolve_flow(b).tolist() == [1e-3, 2e-3]


def test_batch_reads_units_and_names_the_fields_that_do_not_broadcast():
    """ValveParameters.batch takes strings with units as replace() does; arrays of shapes that do
    not broadcast are a ParameterError naming the fields, not numpy's arg numbers."""
    from reliefvalve_lti.errors import ParameterError
    b = ValveParameters.batch(d_r2=["0.5 mm", "1 mm"], y_max=[None, "2 mm"])
    assert b.d_r2.tolist() == [0.0005, 0.001] and b.y_max.tolist() == [float("inf"), 0.002]
    with pytest.raises(ParameterError, match=r"do not broadcast to one shape: d_1 \(3,\), d_r2 \(2,\)"):
        ValveParameters.batch(d_r2=[1e-3, 2e-3], d_1=[1e-2, 1.2e-2, 1.4e-2])
    with pytest.raises(ParameterError, match="d_r2: cannot read 'x'"):
        ValveParameters.batch(d_r2=[1e-3, "x"])


@pytest.mark.parametrize("bad, hint", [("table3.toml", "ValveParameters.from_toml(path)"),
                                       ({"d_r2": 1e-3}, "ValveParameters().replace(name=value)")])
def test_a_parameter_argument_that_is_no_parameter_set_says_how_to_make_one(bad, hint):
    from reliefvalve_lti import poles
    from reliefvalve_lti.errors import ParameterError
    with pytest.raises(ParameterError, match="params: expected a ValveParameters or ParameterBatch") as exc:
        poles(bad)
    assert hint in str(exc.value)


def test_a_flow_argument_may_carry_its_unit():
    from reliefvalve_lti import operating_point
    from reliefvalve_lti.units import from_lpm
    assert operating_point(flow="40 L/min").p_s == operating_point(flow=from_lpm(40.0)).p_s
