"""The small exception hierarchy of cosim.

* :class:`CosimError` - base of everything we raise on purpose; the CLI prints its
  message and exits non-zero, never a traceback.
* :class:`ScenarioError` (``ValueError``) - found before t=0: a malformed or invalid
  scenario. Carries every :class:`Problem` at once, each located by file:line and
  component.variable.
* :class:`SimulationError` (``RuntimeError``) - found during a run: an FMU call that
  failed, an exception in a slave, a non-finite value. Carries the component,
  variable, time and step, and the partial :class:`~cosim.engine.results.RunResult`.
* :class:`FMUError` (``ValueError``) - an FMU that cannot be read or used.
* :class:`MetricError` (``ValueError``) - a metric that cannot be evaluated after a
  run; the results are written first, then it is reported (exit 3).
* :class:`OutputError` (``OSError``) - results that cannot be written (disk full, a
  read-only folder, ``--out`` naming a file); names the path.
* :class:`Interrupted` (``KeyboardInterrupt``) - SIGINT or SIGTERM stopped a run or a
  sweep; carries the partial result. Not a :class:`CosimError` on purpose: like
  ``KeyboardInterrupt`` it passes through ``except Exception`` so that nothing
  records an interrupt as a failure. Exit code 128 + signal number (130, 143).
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
    """A metric that cannot be evaluated on the recorded result (names the metric).

    Raised after the run: ``result`` holds the complete result, which the CLI writes
    before reporting the error (exit 3, like any run that failed).
    """

    exit_code = 3

    def __init__(self, message: str, result=None):
        super().__init__(message)
        self.result = result


class OutputError(CosimError, OSError):
    """Results that cannot be written: names the path and the system's reason.

    ``exit_code`` is 3 when writing failed after a run (a full disk), 2 when the output
    folder was unusable before anything ran (``--out`` naming a file, a read-only folder).
    """

    exit_code = 3

    def __init__(self, message: str, exit_code: int = 3):
        super().__init__(message)
        self.exit_code = exit_code

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class Interrupted(KeyboardInterrupt):
    """SIGINT (Ctrl-C) or SIGTERM stopped a run or a sweep.

    Attributes: ``signum``, ``time`` [s] and ``step`` reached (None outside a run), and
    ``result``: the partial result up to the last complete step. ``exit_code`` is
    ``128 + signum``: 130 for SIGINT, 143 for SIGTERM.
    """

    def __init__(self, signum: int, time: float | None = None, step: int | None = None, result=None):
        import signal

        self.signum, self.time, self.step, self.result = signum, time, step, result
        try:
            self.signame = signal.Signals(signum).name
        except ValueError:
            self.signame = f"signal {signum}"
        self.exit_code = 128 + signum
        at = f" at t={time:.6g} s (step {step})" if time is not None else ""
        super().__init__(f"interrupted by {self.signame}{at}")

    def __str__(self) -> str:
        return str(self.args[0])
