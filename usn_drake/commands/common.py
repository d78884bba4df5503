"""What every subcommand shares: the error a user can fix, the exit statuses a shell loop counts by,
and the reading of Drake's LCM time-out."""

from __future__ import annotations

from usn_drake.errors import UsnDrakeError


class UserError(UsnDrakeError):
    """A mistake in the command line or an input file: reported without a traceback."""


# Exit statuses of ``usn-drake run`` (and every command): a shell loop can count outcomes.
EXIT_OK = 0               # success; also a hardware run that executed, and --until perception/planning
EXIT_ERROR = 1            # the system refused (disk full, read-only, ...)
EXIT_USER_ERROR = 2       # a bad command line or input file, named in the message
EXIT_TRIAL_FAILED = 3     # the trial ran and failed: no executable plan, or the object was not held
EXIT_HARDWARE_FAULT = 4   # --hardware: the robot stopped answering or reported joints that are not finite
EXIT_STATUSES = (f"exit status: {EXIT_OK} success (a --hardware run: executed; --until: stopped as asked), "
                 f"{EXIT_TRIAL_FAILED} the trial ran and failed (result.json says why), "
                 f"{EXIT_USER_ERROR} a bad command line or input file, {EXIT_ERROR} the system refused, "
                 f"{EXIT_HARDWARE_FAULT} the robot faulted (--hardware: silent, or not finite), 130 interrupted")


def no_first_message(exc: Exception) -> str | None:
    """The first line of Drake's error when an LCM subscriber got no first message in time, else None."""
    text = str(exc)
    return text.strip().splitlines()[0] if "Timed out without receiving any message" in text else None
