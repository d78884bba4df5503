"""Each grasping default is declared once, and one grid rule serves every candidate count."""

import ast
import dataclasses
import inspect
import subprocess
import sys

import numpy as np
import pytest

from usn_drake.grasping.candidates import DEFAULT_CANDIDATES, uniform_candidates
from usn_drake.grasping.planner import DEFAULT_TOP, default_candidates
from usn_drake.grasping.robust import RobustGraspSettings

BOUNDS = np.array([[0.50, -0.04, 0.0], [0.58, 0.04, 0.19]])
SPREADS = (0.0, np.pi / 3, np.pi / 2)


def _per_approach_point(c) -> np.ndarray:
    """How many candidates start at each approach point (a direction's rolls x spreads)."""
    _, counts = np.unique(np.round(c.X_WP[:, :3, 3], 12), axis=0, return_counts=True)
    return counts


@pytest.mark.parametrize("kwargs", [{}, dict(min_height=0.03), dict(approach_points="radial", min_height=0.03),
                                    dict(up=(0.0, -1.0, 0.0))])
def test_600_candidates_are_the_papers_grid(kwargs):
    """50 directions (10 azimuths x 5 elevations) x 4 rolls x 3 spreads, bit for bit."""
    paper = uniform_candidates(BOUNDS, n_azimuth=10, elevations_deg=(0.0, 20.0, 40.0, 60.0, 80.0), rolls=4,
                               spreads=SPREADS, **kwargs)
    for c in (default_candidates(BOUNDS, **kwargs), default_candidates(BOUNDS, 600, **kwargs)):
        assert len(c) == DEFAULT_CANDIDATES == 600
        np.testing.assert_array_equal(c.X_WP, paper.X_WP)
        np.testing.assert_array_equal(c.spread, paper.spread)
    assert list(_per_approach_point(paper)) == [12] * 50


@pytest.mark.parametrize("count", [100, 601, 1200])
def test_other_counts_get_a_grid_of_the_same_family(count):
    """No count is special: about ``count`` candidates, the paper's 3 spreads and 4 rolls at every
    direction, elevations from 0 to 80 degrees."""
    c = default_candidates(BOUNDS, count)
    assert 0.9 * count <= len(c) <= count
    np.testing.assert_array_equal(np.unique(c.spread), SPREADS)
    assert set(_per_approach_point(c)) == {12}
    lo, hi = BOUNDS
    d = (c.X_WP[:, :3, 3] - (lo + hi) / 2) / ((hi - lo) / 2 * 1.5)     # the grid's unit directions
    elevation = np.rad2deg(np.arcsin(np.clip(d[:, 2], -1, 1)))
    assert elevation.min() == pytest.approx(0.0, abs=1e-9) and elevation.max() == pytest.approx(80.0)


def test_601_candidates_are_the_600_grid():
    """The nearest grid to 601 is the paper's own."""
    np.testing.assert_array_equal(default_candidates(BOUNDS, 601).X_WP, default_candidates(BOUNDS, 600).X_WP)


def _shared_fields() -> list[str]:
    from usn_drake.station.scenario import GraspingConfig

    core = {f.name for f in dataclasses.fields(RobustGraspSettings)}
    return [f.name for f in dataclasses.fields(GraspingConfig) if f.name in core]


def test_scenario_and_core_agree_on_every_shared_default():
    from usn_drake.experiments.grasp_sim import GraspSimConfig
    from usn_drake.station.scenario import GraspingConfig, TrialConfig

    core, scenario = RobustGraspSettings(), GraspingConfig()
    shared = _shared_fields()
    assert shared == ["candidates", "metric", "mu", "top", "table_clearance", "approach_points",
                      "fingertips_on_table", "top_down", "pinch"]
    for name in shared:
        assert getattr(scenario, name) == getattr(core, name), name
    assert TrialConfig().pregrasp_distance == core.pregrasp_distance
    assert core.top == DEFAULT_TOP
    assert core.candidates == GraspSimConfig().candidates == DEFAULT_CANDIDATES


def test_scenario_declares_no_shared_default_of_its_own():
    """A literal default in the scenario's config would be a second declaration, even one that agrees."""
    from usn_drake.scene import schema

    tree = ast.parse(inspect.getsource(schema))
    classes = {node.name: node for node in tree.body if isinstance(node, ast.ClassDef)}
    mine = {"GraspingConfig": set(_shared_fields()), "TrialConfig": {"pregrasp_distance"}}
    for cls, names in mine.items():
        for stmt in classes[cls].body:
            if isinstance(stmt, ast.AnnAssign) and stmt.target.id in names:
                assert not isinstance(stmt.value, ast.Constant), f"{cls}.{stmt.target.id} re-declares its default"


def test_grasping_config_keeps_its_yaml_keys():
    from usn_drake.station.scenario import GraspingConfig

    assert [f.name for f in dataclasses.fields(GraspingConfig)] == [
        "candidates", "metric", "mu", "top", "table_clearance", "approach_points", "fingertips_on_table",
        "top_down", "pinch", "rollout_grasps", "rollout_samples", "rollout_processes"]


def test_the_grasping_core_loads_without_drake_torch_or_the_station():
    """The scenario reads its defaults from the core: importing them must stay cheap."""
    heavy = ("pydrake", "torch", "trimesh", "usn_drake.station")
    code = f"import sys, usn_drake.grasping.robust; print(sorted(m for m in {heavy!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
