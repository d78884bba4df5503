"""Shared fixtures: one station build per test module that needs it (a build takes ~2 s)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
DEFAULT_SCENARIO = REPO / "scenarios" / "default.yaml"


@pytest.fixture(scope="session")
def default_scenario():
    from usn_drake.station.scenario import load_scenario

    return load_scenario(DEFAULT_SCENARIO)


def fixed_context(station):
    """A diagram context with the drivers' inputs holding the initial pose."""
    from usn_drake.station.scenario import PandaDriver

    context = station.diagram.CreateDefaultContext()
    for name, driver in station.scenario.model_drivers.items():
        if isinstance(driver, PandaDriver):
            station.diagram.GetInputPort(f"{name}.position").FixValue(context, np.asarray(driver.initial_position))
        else:
            station.diagram.GetInputPort(f"{name}.command").FixValue(context, np.zeros(4))
    return context
