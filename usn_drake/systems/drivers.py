"""Simulated drivers: what the real robots' command interfaces become in Drake.

The Barrett's motor mapping is ``scene.barrett_motors`` (the rollouts close the hand with it too),
named here with the rest.
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import MatrixGain

from usn_drake.scene.barrett_motors import BarrettMotorsToDesiredState  # noqa: F401 (re-exported)

BARRETT_MOTORS = ("spread", "finger1", "finger2", "finger3")


def GravityCompensation(plant: MultibodyPlant, model_instances) -> Diagram:
    """Feed-forward torques that cancel gravity on the actuated joints of one model instance (or
    of each of a sequence of them).

    Drake's own InverseDynamics (gravity mode), computed once for the whole plant, followed by
    each instance's actuation selection: a small diagram with one input (``plant_state``) and one
    output per instance, in the order given (``actuation`` for a single instance, else
    ``actuation_<instance name>``). It runs every plant step, in C++, with no Python call."""
    instances = list(model_instances) if isinstance(model_instances, (list, tuple)) else [model_instances]
    builder = DiagramBuilder()
    gravity = builder.AddNamedSystem("inverse_dynamics", InverseDynamics(
        plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
    builder.ExportInput(gravity.get_input_port_estimated_state(), "plant_state")
    B = plant.MakeActuationMatrix()                      # nv x all actuators
    for instance in instances:
        name = plant.GetModelInstanceName(instance)
        cols = [int(i) for i in plant.GetJointActuatorIndices(instance)]
        select = builder.AddNamedSystem(f"actuated_joints_{name}", MatrixGain(np.ascontiguousarray(B[:, cols].T)))
        builder.Connect(gravity.get_output_port(), select.get_input_port())
        builder.ExportOutput(select.get_output_port(), "actuation" if len(instances) == 1 else f"actuation_{name}")
    diagram = builder.Build()
    diagram.set_name("gravity_compensation")
    return diagram
