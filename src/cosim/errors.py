"""The small exception hierarchy of cosim.

* :class:`CosimError` - base of everything we raise on purpose; the CLI prints its
  message and exits non-zero, never a traceback.
* :class:`ScenarioError` (``ValueError``) - found before t=0: a malformed or invalid
  scenario. Carries every :class:`Problem` at once, each located by file:line and
  component.variable.
* :class:`SimulationError` (``RuntimeError``) - found during a run: an FMU call that
  failed, an exception in a slave, a non-finite value. Carries the component,
  variable, time and step, and the partial :class:`~cosim.results.RunResult`.
* :class:`FMUError` (``ValueError``) - an FMU that cannot be read or used.
"""
from __future__ import annotations

from dataclasses import dataclass


class CosimError(Exception):
    """Base of cosim's own errors. ``exit_code`` is what the CLI returns."""

    exit_code = 1


@dataclass(frozen=True)
class Problem:
    """One located problem in a scenario.

    ``file`` and ``line`` (1-based, or None) locate it in the YAML; ``where`` names the
    component, variable or field (e.g. ``damper.F_hard``); ``message`` says what is wrong.
    """

    message: str
    file: str | None = None
    line: int | None = None
    where: str | None = None

    def __str__(self) -> str:
        loc = self.file or "<scenario>"
        if self.line is not None:
            loc += f":{self.line}"
        return f"{loc}: {self.where + ': ' if self.where else ''}{self.message}"


class ScenarioError(CosimError, ValueError):
    """Invalid scenario; ``problems`` lists every problem found (all reported at once)."""

    exit_code = 2

    def __init__(self, problems: list[Problem]):
        self.problems = list(problems)
        n = len(self.problems)
        head = f"scenario has {n} problem{'s' if n != 1 else ''}:"
        super().__init__("\n".join([head] + [f"  {p}" for p in self.problems]))


class FMUError(CosimError, ValueError):
    """An FMU that cannot be read, or lacks what the scenario needs."""

    exit_code = 2


class SimulationError(CosimError, RuntimeError):
    """A run that failed after t=0.

    Attributes: ``component``, ``variable`` (or None), ``time`` [s], ``step`` (integer
    index of the macro step), ``reason``, and ``result``: the partial result recorded
    up to the last good step (also written to disk by the CLI).
    """

    exit_code = 3

    def __init__(self, reason: str, component: str, time: float, step: int, variable: str | None = None,
                 result=None):
        self.reason, self.component, self.variable = reason, component, variable
        self.time, self.step, self.result = time, step, result
        where = component + (f".{variable}" if variable else "")
        super().__init__(f"run failed at t={time:.6g} s (step {step}) in {where}: {reason}")


class MetricError(CosimError, ValueError):
    """A metric that cannot be evaluated on the recorded result (names the metric)."""

    exit_code = 2
