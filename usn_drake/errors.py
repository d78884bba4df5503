"""The user-facing errors, in a module light enough for the CLI to import at start-up.

Each is raised by the module named in its docstring and re-exported there; the
command line reports them as one line naming the file or value at fault, with
exit status 2, instead of a traceback.
"""

from __future__ import annotations


class CheckpointError(ValueError):
    """A checkpoint that is missing, corrupt, or does not fit what was asked for (``completion.checkpoints``)."""


class DatasetError(ValueError):
    """A dataset folder that is missing, incomplete or built with other options (``data.dataset``)."""


class CloudError(ValueError):
    """A point cloud that cannot be put in a grid: empty, non-finite, degenerate (``geometry.grids``)."""


class GraspFileError(ValueError):
    """A grasps or mesh file that cannot be read (``app.grasp_files``)."""


class RequestError(ValueError):
    """A request out of range or too large for this machine: a seed, or samples and candidates
    whose memory estimate is over the limit (``app.complete_files``); the message says how much."""
