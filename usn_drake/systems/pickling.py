"""Drake values that cross to the planning worker process as plain data.

pydrake 1.51.1 pickles neither its configuration structs nor its trajectories.
The planning worker (``systems.background``) is handed the scenario's settings
and hands back a planned motion, so those are registered with ``copyreg`` here:

* configuration structs (the plant's, the simulator's, a camera's, the
  visualisation's, a model directive) travel as the YAML Drake itself writes
  for them and are read back with ``yaml_load_typed``;
* a ``PiecewisePolynomial`` travels as its breaks and every segment's
  polynomial coefficients, and is rebuilt from exactly those doubles, so the
  rebuilt trajectory evaluates to the same bits.

Importing this module registers them (in each process that pickles or unpickles).
"""

from __future__ import annotations

import copyreg

import numpy as np
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.multibody.parsing import ModelDirective
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.polynomial import Polynomial
from pydrake.systems.analysis import SimulatorConfig
from pydrake.systems.sensors import CameraConfig
from pydrake.trajectories import PiecewisePolynomial
from pydrake.visualization import VisualizationConfig

YAML_TYPES = (MultibodyPlantConfig, SimulatorConfig, CameraConfig, VisualizationConfig, ModelDirective)


def _from_yaml(schema: type, text: str):
    return yaml_load_typed(schema=schema, data=text)


def _reduce_yaml(value):
    return _from_yaml, (type(value), yaml_dump_typed(value))


def trajectory_coefficients(trajectory: PiecewisePolynomial) -> tuple[np.ndarray, list]:
    """(breaks, coefficients): ``coefficients[s][r][c]`` is segment s's polynomial at (r, c),
    lowest degree first."""
    rows, cols = trajectory.rows(), trajectory.cols()
    coefficients = [[[np.asarray(trajectory.getPolynomial(s, r, c).GetCoefficients(), float)
                      for c in range(cols)] for r in range(rows)]
                    for s in range(trajectory.get_number_of_segments())]
    return np.asarray(trajectory.get_segment_times(), float), coefficients


def trajectory_from_coefficients(breaks, coefficients) -> PiecewisePolynomial:
    """The ``PiecewisePolynomial`` with these breaks and segment coefficients."""
    matrices = []
    for segment in coefficients:
        matrix = np.empty((len(segment), len(segment[0])), dtype=object)
        for r, row in enumerate(segment):
            for c, coefficient in enumerate(row):
                matrix[r, c] = Polynomial(np.asarray(coefficient, float))
        matrices.append(matrix)
    return PiecewisePolynomial(matrices, list(np.asarray(breaks, float)))


def _reduce_trajectory(trajectory: PiecewisePolynomial):
    return trajectory_from_coefficients, trajectory_coefficients(trajectory)


for _type in YAML_TYPES:
    copyreg.pickle(_type, _reduce_yaml)
copyreg.pickle(PiecewisePolynomial, _reduce_trajectory)
