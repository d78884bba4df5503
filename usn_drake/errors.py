"""The user-facing errors, in a module light enough for the CLI to import at start-up.

Every one derives from ``UsnDrakeError``: the command line reports any of them
as one line naming the file or value at fault, with exit status 2, instead of a
traceback. Each is raised by the module named in its docstring; the errors of
output paths (``OutputError``) and of the experiments (``ExperimentError``)
live beside their checks and derive from it too. Each also keeps its builtin
kind (``ValueError``), so code that caught that still does.
"""

from __future__ import annotations


class UsnDrakeError(Exception):
    """A mistake in a command line or an input a user gave: the message says what and where."""


class ScenarioError(UsnDrakeError, ValueError):
    """A user mistake in a scenario file; the message names the file and key (``station.scenario``,
    ``station.yaml_check``, and ``scene.models`` for the directives and the table frame)."""


class CheckpointError(UsnDrakeError, ValueError):
    """A checkpoint that is missing, corrupt, or does not fit what was asked for (``completion.checkpoints``)."""


class DatasetError(UsnDrakeError, ValueError):
    """A dataset folder that is missing, incomplete or built with other options (``data.dataset``)."""


class CloudError(UsnDrakeError, ValueError):
    """A point cloud that cannot be put in a grid: empty, non-finite, degenerate (``geometry.grids``)."""


class GraspFileError(UsnDrakeError, ValueError):
    """A grasps or mesh file that cannot be read (``app.grasp_files``)."""


class RequestError(UsnDrakeError, ValueError):
    """A request out of range or too large for this machine: a seed, or samples and candidates
    whose memory estimate is over the limit (``app.complete_files``); the message says how much."""


class PerceptionError(UsnDrakeError, RuntimeError):
    """The camera sees too few of the object's points to go on (``app.trial_run``,
    ``systems.completion_system``): the scene, not the code, is at fault."""


class HardwareFault(Exception):
    """The robot on the bus stopped answering, or reported a state that is not finite
    (``systems.hardware_guards``): the run stops, and with it the commands, so the robot's own
    driver holds it. Not a ``RuntimeError``: a failed physics step is one, and must not be
    taken for this."""
