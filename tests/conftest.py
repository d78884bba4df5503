"""Shared fixtures: one station build per test module that needs it (a build takes ~2 s)."""

from __future__ import annotations

from pathlib import Path

from usn_drake.process_settings import apply_process_settings

apply_process_settings()   # as the command does: NumPy's huge-page advice off, here and in children

import numpy as np
import pytest
import trimesh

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


@pytest.fixture(scope="module")
def can_cloud(tmp_path_factory):
    """The camera's view of a can on the table, as `run` saves it (.npz, world frame)."""
    from usn_drake.data.views import look_at, render_partial_view

    can = trimesh.creation.cylinder(radius=0.035, height=0.12, sections=64)
    can.apply_translation([0.55, 0.0, 0.06])
    X_WC = look_at([0.55, 0.65, 0.40], [0.55, 0.0, 0.06])
    path = tmp_path_factory.mktemp("cloud") / "can.npz"
    np.savez(path, points=render_partial_view(can, X_WC).points_W, X_WC=X_WC)
    return path
