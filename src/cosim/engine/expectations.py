"""Expectations: a scenario's ``expect:`` bounds checked against a run's metrics, as typed records."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class Check:
    """One ``expect:`` bound checked: ``min <= value <= max`` (a missing side is unbounded; the bounds are
    finite, validation refuses NaN and inf ones, and a value that is not finite fails).

    ``line`` is the bound's line in the scenario file (or None); ``unit`` the metric's.
    """

    metric: str
    value: float
    min: float | None
    max: float | None
    ok: bool
    line: int | None = None
    unit: str = "1"
    reason: str | None = None

    @property
    def interval(self) -> str:
        """The bound as text without "None": ``in [541, 1216]``, ``<= 0.5``, ``>= 3``."""
        if self.min is not None and self.max is not None:
            return f"in [{self.min:g}, {self.max:g}]"
        return f"<= {self.max:g}" if self.max is not None else f">= {self.min:g}"

    def __str__(self) -> str:
        u = "" if self.unit in ("1", "") else f" {self.unit}"
        return f"{self.metric} = {self.value:.6g}{u} {self.interval}: {'ok' if self.ok else 'FAILED'}"

    def to_dict(self) -> dict:
        return asdict(self)


def check_expectations(scenario, metrics: dict) -> list[Check]:
    """Check each of ``scenario.expect`` against ``metrics`` (name -> value, or a result with ``.metrics``)."""
    values = getattr(metrics, "metrics", metrics)
    out = []
    for name, b in scenario.expect.items():
        v = float(values[name])
        # a NaN or inf metric meets no bound (inf would pass a lone min)
        ok = math.isfinite(v) and (b.min is None or v >= b.min) and (b.max is None or v <= b.max)
        m = scenario.metrics.get(name)
        out.append(Check(name, v, b.min, b.max, bool(ok), b.line, getattr(m, "unit", "1"), b.reason))
    return out
