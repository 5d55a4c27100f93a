"""Root conftest: scenario YAMLs with an ``expect:`` block are collected as tests.

Drop a YAML into ``scenarios/`` and ``make test`` runs it and checks every bound.

Also: pytest leaves through ``os._exit`` with its own exit status once everything is
reported, because pythonfmu binaries loaded in the process were seen to corrupt the
heap during interpreter finalisation (rarely), which would turn a green run into an
abort. Nothing is lost: the summary has been printed and files are closed by then, and the
temporary folders (fmpy's extraction folders, imported SSP archives) are removed first.
"""
from __future__ import annotations

import sys

import pytest
import yaml


def pytest_collect_file(parent, file_path):
    if file_path.suffix == ".yaml" and file_path.parent.name == "scenarios":
        try:
            data = yaml.safe_load(file_path.read_text())
        except yaml.YAMLError:
            data = {"expect": True}  # let the item report the located error
        if isinstance(data, dict) and data.get("expect"):
            return ScenarioFile.from_parent(parent, path=file_path)
    return None


class ScenarioFile(pytest.File):
    def collect(self):
        yield ScenarioItem.from_parent(self, name="expect")


class ScenarioItem(pytest.Item):
    def runtest(self):
        from cosim.engine.expectations import check_expectations
        from cosim.engine.master import simulate
        from cosim.engine.scenario import load_scenario

        scenario = load_scenario(self.path)
        result = simulate(scenario)
        failed = [c for c in check_expectations(scenario, result) if not c.ok]
        if failed:
            raise ExpectationFailed(self.path, failed)

    def repr_failure(self, excinfo):
        if isinstance(excinfo.value, ExpectationFailed):
            return str(excinfo.value)
        from cosim.errors import CosimError

        if isinstance(excinfo.value, CosimError):
            return str(excinfo.value)
        return super().repr_failure(excinfo)

    def reportinfo(self):
        return self.path, 0, f"scenario {self.path.name}"


class ExpectationFailed(AssertionError):
    def __init__(self, path, failed):
        lines = [f"{path}:{c.line}: {c.metric} = {c.value:.6g} outside the bound {c.interval}" for c in failed]
        super().__init__("\n".join(lines))


def pytest_sessionfinish(session, exitstatus):
    session.config._cosim_exitstatus = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    code = getattr(config, "_cosim_exitstatus", None)
    if code is not None and "fmpy" in sys.modules:
        from cosim.engine.fmu import leave  # removes the temporary folders, which os._exit would leave behind

        leave(code)
