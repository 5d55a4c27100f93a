"""Units: the one place where cosim converts between units.

FMI unit strings (``m/s2``, ``N.s/m``, ``1``) and user strings (``"60 km/h"``) are
converted to ``(gain, offset)`` pairs or SI magnitudes. A small table of exact
factors handles the units our scenarios and data use without importing pint (which
costs ~0.4 s of start-up); anything else (offset units such as ``degC``, rare units)
goes to pint. ``tests/test_api.py`` checks the table against pint.
"""
from __future__ import annotations

import math
import re
from functools import lru_cache

_UNIT_RE = re.compile(r"([A-Za-z])(\d)")

# name -> (factor to SI, exponents of (m, kg, s, A, K, rad)); exact values only
_L, _M, _T, _I, _K, _R = ((1, 0, 0, 0, 0, 0), (0, 1, 0, 0, 0, 0), (0, 0, 1, 0, 0, 0), (0, 0, 0, 1, 0, 0),
                          (0, 0, 0, 0, 1, 0), (0, 0, 0, 0, 0, 1))
_NONE = (0, 0, 0, 0, 0, 0)


def _dims(*pairs):
    out = [0] * 6
    for d, e in pairs:
        for i in range(6):
            out[i] += d[i] * e
    return tuple(out)


_N = _dims((_M, 1), (_L, 1), (_T, -2))
_TABLE: dict[str, tuple[float, tuple]] = {
    "dimensionless": (1.0, _NONE), "m": (1.0, _L), "mm": (1e-3, _L), "cm": (1e-2, _L), "km": (1e3, _L),
    "s": (1.0, _T), "ms": (1e-3, _T), "min": (60.0, _T), "h": (3600.0, _T), "hour": (3600.0, _T),
    "kg": (1.0, _M), "g": (1e-3, _M), "N": (1.0, _N), "kN": (1e3, _N),
    "J": (1.0, _dims((_N, 1), (_L, 1))), "kJ": (1e3, _dims((_N, 1), (_L, 1))),
    "W": (1.0, _dims((_N, 1), (_L, 1), (_T, -1))), "Pa": (1.0, _dims((_N, 1), (_L, -2))),
    "bar": (1e5, _dims((_N, 1), (_L, -2))), "kPa": (1e3, _dims((_N, 1), (_L, -2))),
    "V": (1.0, _dims((_M, 1), (_L, 2), (_T, -3), (_I, -1))), "mV": (1e-3, _dims((_M, 1), (_L, 2), (_T, -3), (_I, -1))),
    "A": (1.0, _I), "Hz": (1.0, _dims((_T, -1))), "K": (1.0, _K), "rad": (1.0, _R),
}
_TOKEN = re.compile(r"^([A-Za-z]+)(?:\*\*(-?\d+(?:\.\d+)?))?$")


def pint_unit(fmi_unit: str | None) -> str:
    """Translate an FMI unit string (``m/s2``, ``N.s/m``, ``1``) into pint syntax."""
    if fmi_unit in (None, "", "1", "-"):
        return "dimensionless"
    return _UNIT_RE.sub(r"\1**\2", fmi_unit.replace(".", "*"))


@lru_cache(maxsize=1)
def ureg():
    """The shared pint registry (imported on first use only)."""
    import pint

    return pint.UnitRegistry()


@lru_cache(maxsize=256)
def _fast(unit: str) -> tuple[float, tuple] | None:
    """``(factor to SI, dimension exponents)`` of a pint-syntax unit from the table, or None."""
    unit = unit.replace(" ", "")
    if unit in ("", "dimensionless", "1"):
        return 1.0, _NONE
    parts = unit.split("/")
    factor, dims = 1.0, [0.0] * 6
    for i, part in enumerate(parts):
        sign = 1 if i == 0 else -1
        for tok in part.split("*") if part not in ("1", "") else []:
            m = _TOKEN.match(tok)
            if m is None or m[1] not in _TABLE:
                return None
            e = sign * (float(m[2]) if m[2] else 1.0)
            f, d = _TABLE[m[1]]
            factor *= f**e
            for j in range(6):
                dims[j] += d[j] * e
    return factor, tuple(dims)


def unit_factor(from_unit: str | None, to_unit: str | None) -> tuple[float, float]:
    """``(gain, offset)`` converting values in FMI unit ``from_unit`` to ``to_unit``.

    Raises
    ------
    ValueError
        If the units are unknown to pint or of different dimensions.
    """
    if (from_unit or "1") == (to_unit or "1"):
        return 1.0, 0.0
    for u in (from_unit, to_unit):
        if u is not None and len(u) > MAX_QUANTITY_CHARS:
            raise ValueError(f"unit {_show(u)} is not a unit (longer than {MAX_QUANTITY_CHARS} characters)")
    a, b = _fast(pint_unit(from_unit)), _fast(pint_unit(to_unit))
    if a is not None and b is not None:
        if not all(math.isclose(x, y, abs_tol=1e-12) for x, y in zip(a[1], b[1])):
            raise ValueError(f"units {_show(from_unit)} and {_show(to_unit)} are not compatible (DimensionalityError)")
        return a[0] / b[0], 0.0
    u = ureg()
    try:
        z = u.Quantity(0.0, pint_unit(from_unit)).to(pint_unit(to_unit)).magnitude
        one = u.Quantity(1.0, pint_unit(from_unit)).to(pint_unit(to_unit)).magnitude
    except Exception as exc:
        raise ValueError(f"units {_show(from_unit)} and {_show(to_unit)} are not compatible "
                         f"({type(exc).__name__})") from None
    return one - z, z


#: most characters of a number with a unit (``"1.2345678901234567e-05 kg.m2/s2"`` is 32): a longer text is not
#: handed to pint, whose parser takes time growing with the square of the length (a 16 000-character text
#: took 30 s, a 1 MB one hours)
MAX_QUANTITY_CHARS = 100


def _show(value) -> str:
    """``repr(value)`` for a message, cut in the middle to 80 characters with its length."""
    r = repr(value)
    n = len(value) if isinstance(value, str) else len(r)
    return r if len(r) <= 80 else f"{r[:64]}...{r[-13:]} ({n} characters)"


_NUMBER = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(.*?)\s*$")


class UnitSyntaxError(ValueError):
    """A string that is not a number with a unit."""


def convert_string(text: str, to_unit: str | None) -> float:
    """Magnitude of ``"60 km/h"`` in FMI unit ``to_unit`` (a bare number is taken as already in it).

    Raises :class:`UnitSyntaxError` when ``text`` cannot be read and ValueError when the
    units do not match.
    """
    if len(text) > MAX_QUANTITY_CHARS:
        raise UnitSyntaxError(f"cannot read {_show(text)} as a number with unit (longer than {MAX_QUANTITY_CHARS} "
                              "characters)")
    m = _NUMBER.match(text)
    if m is not None:
        value, unit = float(m[1]), m[2]
        if not unit:
            return value
        fast_from, fast_to = _fast(unit), _fast(pint_unit(to_unit))
        if fast_from is not None and fast_to is not None:
            if all(math.isclose(x, y, abs_tol=1e-12) for x, y in zip(fast_from[1], fast_to[1])):
                return value * fast_from[0] / fast_to[0]
            raise ValueError(f"units {_show(unit)} and {_show(to_unit)} are not compatible")
    try:
        q = ureg().Quantity(text)
    except Exception:
        raise UnitSyntaxError(f"cannot read {_show(text)} as a number with unit") from None
    if isinstance(q, (int, float)):
        return float(q)
    try:
        return float(q.to(pint_unit(to_unit)).magnitude)
    except Exception:
        raise ValueError(f"units of {_show(text)} and {_show(to_unit)} are not compatible") from None
