"""Port names of the station, in one place: the simulated station and the hardware
interface export exactly these, and the trial connects to them by name.

Names follow Drake's manipulation station: ``<model>.position`` in,
``<model>.position_measured`` / ``.state_estimated`` out for the arm;
``<model>.command`` in and ``<model>.state_measured`` out for the hand.
"""

from __future__ import annotations

from dataclasses import dataclass

# Ground truth: only a simulation has these (no hardware twin).
SIM_ONLY_PLANT_STATE = "plant_state"
SIM_ONLY_BODY_POSES = "body_poses"
SIM_ONLY_QUERY_OBJECT = "query_object"
SIM_ONLY_PORTS = (SIM_ONLY_PLANT_STATE, SIM_ONLY_BODY_POSES, SIM_ONLY_QUERY_OBJECT)


@dataclass(frozen=True)
class DriverPorts:
    command: str                       # input
    position_measured: str | None = None
    state_estimated: str | None = None
    state_measured: str | None = None

    @property
    def outputs(self) -> tuple[str, ...]:
        return tuple(p for p in (self.position_measured, self.state_estimated, self.state_measured) if p)


def driver_port_names(instance_name: str, driver) -> DriverPorts:
    """The ports one driven model exposes, by the kind of its driver config."""
    from usn_drake.station.scenario import PandaDriver  # light: avoids a cycle at import time

    if isinstance(driver, PandaDriver):
        return DriverPorts(command=f"{instance_name}.position",
                           position_measured=f"{instance_name}.position_measured",
                           state_estimated=f"{instance_name}.state_estimated")
    return DriverPorts(command=f"{instance_name}.command", state_measured=f"{instance_name}.state_measured")
