"""The hardware interface: the simulated station's twin, over LCM.

``build_hardware_interface`` makes a diagram with exactly the ports of
``build_station`` except the simulation-only ground truth
(``usn_drake.station.ports.SIM_ONLY_PORTS``), with the same sizes and value
types, so a trial runs unchanged on either (``make_station(...,
hardware=True)``: one entry, two twins). Behind the ports:

- the Panda: Drake's ``lcmt_panda_command`` (position mode) out on
  ``PANDA_COMMAND`` and ``lcmt_panda_status`` in on ``PANDA_STATUS``, through
  ``pydrake.manipulation``'s PandaCommandSender / PandaStatusReceiver;
- the Barrett: its own ``lcmt_barrett_command`` / ``lcmt_barrett_status`` on
  ``BARRETT_COMMAND`` / ``BARRETT_STATUS`` (``usn_drake/lcmtypes``; the
  systems in ``usn_drake.systems.barrett_lcm``);
- each camera: Drake's ``lcmt_image_array`` on
  ``DRAKE_RGBD_CAMERA_IMAGES_<camera>`` (what Drake's ApplyCameraConfig
  publishes: RGBA8 colour and 16-bit millimetre depth, zlib), decoded by
  Drake's LcmImageArrayToImages into the same images, and the perception
  camera's depth image into the same perception stage as in simulation
  (``object_cloud``, ``camera_pose``). Depth may also be 32-bit float metres.
  Depth images must be compressed (zlib or PNG): for an uncompressed image
  drake 1.51's decoder copies width x height x channels bytes, a quarter of a
  float depth image and half of a 16-bit one (colour, one byte a channel,
  comes whole).

Each driver and camera names the bus in ``scenario.lcm_buses`` its messages
travel on (``lcm_bus``); a "default" bus the scenario does not name is Drake's
default LCM URL, as in Drake's hardware_sim. The ``lcm`` argument replaces
every bus by one interface (tests use ``DrakeLcm("memq://")``).

Every subscriber waits a bounded wall-clock time for its first message when
the Simulator initialises (``first_message_timeout``, Drake's
``wait_for_message_on_initialization_timeout``) and raises naming the channel
when none came, instead of hanging or reporting a made-up state.

Models without a hardware twin: the table height comes from a plant built from
the scenario's directives alone (robot, hand, table; the object is unknown on
hardware), kept as ``HardwareInterface.plant`` for controllers and IK.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

from drake import lcmt_image_array, lcmt_panda_command, lcmt_panda_status
from pydrake.geometry import Meshcat
from pydrake.lcm import DrakeLcmInterface, DrakeLcmParams
from pydrake.manipulation import PandaCommandSender, PandaControlMode, PandaStatusReceiver
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.lcm import ApplyLcmBusConfig, LcmInterfaceSystem, LcmPublisherSystem, LcmSubscriberSystem
from pydrake.systems.primitives import Multiplexer
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U, LcmImageArrayToImages

from usn_drake.lcmtypes import lcmt_barrett_command, lcmt_barrett_status
from usn_drake.station import ports
from usn_drake.station.builder import (
    Station,
    add_perception,
    build_station,
    camera_pose_in_world,
    directives_plant,
    table_top_z,
)
from usn_drake.station.scenario import BarrettDriver, PandaDriver, Scenario, ScenarioError
from usn_drake.systems.barrett_lcm import (
    BARRETT_COMMAND_CHANNEL,
    BARRETT_STATUS_CHANNEL,
    BarrettCommandSender,
    BarrettStatusReceiver,
)
from usn_drake.systems.hardware_guards import CommandLimiter, StatusWatch
from usn_drake.systems.perception import ImageSizeCheck

PANDA_COMMAND_CHANNEL = "PANDA_COMMAND"
PANDA_STATUS_CHANNEL = "PANDA_STATUS"
CAMERA_CHANNEL_PREFIX = "DRAKE_RGBD_CAMERA_IMAGES_"  # + camera name, as Drake's ApplyCameraConfig publishes
FIRST_MESSAGE_TIMEOUT = 10.0   # s of wall-clock time a subscriber waits at initialisation (Drake's value)
COMMAND_PERIOD = 0.005         # s between command messages (Drake's LCM drivers run at 200 Hz)


@dataclass(frozen=True)
class DriverChannels:
    """The LCM channels of one driven model."""

    command: str
    status: str


def default_channels(driver) -> DriverChannels:
    """Drake-like channel names by driver type: PANDA_COMMAND / PANDA_STATUS, BARRETT_COMMAND / BARRETT_STATUS.

    Two robots of one type on one network keep these names on separate buses
    (``DrakeLcmParams.channel_suffix``) or get their own through ``channels``.
    """
    if isinstance(driver, PandaDriver):
        return DriverChannels(PANDA_COMMAND_CHANNEL, PANDA_STATUS_CHANNEL)
    if isinstance(driver, BarrettDriver):
        return DriverChannels(BARRETT_COMMAND_CHANNEL, BARRETT_STATUS_CHANNEL)
    raise ScenarioError(f"no hardware interface for driver {type(driver).__name__}")


@dataclass
class HardwareInterface:
    """The hardware twin of ``Station``: its diagram exports the same non-simulation-only ports.

    Args:
        diagram: the interface diagram (run it in a Simulator, in real time on hardware).
        plant: robot, hand and table from the scenario's directives (finalised; not in the diagram).
        scenario: the scenario it was built from.
        table_z: world height of the table top (from ``scenario.table_frame``).
        X_WC: depth-sensor pose in the world of each camera (from its CameraConfig).
        channels: the command and status channel of each driven model, by model instance name.
        camera_channels: the image channel of each camera, by camera name.
        lcm: the LCM interface given to ``build_hardware_interface`` (None: the scenario's buses).
        meshcat: kept for the caller; the interface draws nothing itself.
    """

    diagram: Diagram
    plant: MultibodyPlant
    scenario: Scenario
    table_z: float
    X_WC: dict[str, RigidTransform] = field(default_factory=dict)
    channels: dict[str, DriverChannels] = field(default_factory=dict)
    camera_channels: dict[str, str] = field(default_factory=dict)
    lcm: DrakeLcmInterface | None = None
    meshcat: Meshcat | None = None
    simulated = False                     # the real robot: nothing here knows the object


class _Buses:
    """Resolves a config's ``lcm_bus`` to its LCM interface and keeps channels unique per bus."""

    def __init__(self, builder: DiagramBuilder, scenario: Scenario, lcm: DrakeLcmInterface | None):
        self._lcm = lcm
        self._used: dict[tuple[str, str], str] = {}
        if lcm is not None:
            builder.AddNamedSystem("lcm_interface", LcmInterfaceSystem(lcm))  # the Simulator pumps it
            self._buses = None
        else:
            params = {"default": DrakeLcmParams()}
            params.update(scenario.lcm_buses)
            self._buses = ApplyLcmBusConfig(params, builder)

    def find(self, key: str, bus_name: str) -> DrakeLcmInterface:
        if self._lcm is not None:
            return self._lcm
        if bus_name not in self._buses.GetAllBusNames():
            raise ScenarioError(f"{key}.lcm_bus: no LCM bus named {bus_name!r} in lcm_buses")
        return self._buses.Find(key, bus_name)

    def claim(self, key: str, bus_name: str, channel: str) -> None:
        bus = "<lcm argument>" if self._lcm is not None else bus_name
        if (bus, channel) in self._used:
            raise ScenarioError(f"{key}: channel {channel!r} on LCM bus {bus!r} is already used by "
                                f"{self._used[(bus, channel)]}")
        self._used[(bus, channel)] = key


def _apply_driver_configs_interface(builder: DiagramBuilder, plant: MultibodyPlant, scenario: Scenario,
                                    buses: _Buses, channels: dict[str, DriverChannels], timeout: float,
                                    period: float) -> None:
    """Each driven model's command publisher and status subscriber, exported under the station's port
    names; every status watched (``systems.hardware_guards``), every arm command limited."""
    watch = builder.AddNamedSystem("status_watch", StatusWatch(period))
    for instance_name, driver in scenario.model_drivers.items():
        key = f"model_drivers.{instance_name}"
        if not plant.HasModelInstanceNamed(instance_name):
            raise ScenarioError(f"{key}: no model instance of that name in directives")
        instance = plant.GetModelInstanceByName(instance_name)
        names = ports.driver_port_names(instance_name, driver)
        ch = channels[instance_name]
        lcm = buses.find(key, driver.lcm_bus)
        buses.claim(key, driver.lcm_bus, ch.command)
        buses.claim(key, driver.lcm_bus, ch.status)
        if isinstance(driver, PandaDriver):
            n = plant.num_positions(instance)
            sender = builder.AddNamedSystem(f"{instance_name}.command_sender",
                                            PandaCommandSender(n, PandaControlMode.kPosition))
            publisher = builder.AddNamedSystem(f"{instance_name}.command_publisher", LcmPublisherSystem.Make(
                channel=ch.command, lcm_type=lcmt_panda_command, lcm=lcm, publish_period=period,
                use_cpp_serializer=True))
            builder.Connect(sender.get_output_port(), publisher.get_input_port())
            limiter = builder.AddNamedSystem(f"{instance_name}.command_limiter",
                                             CommandLimiter(plant.GetVelocitiesFromArray(
                                                 instance, plant.GetVelocityUpperLimits())))
            builder.Connect(limiter.GetOutputPort("limited"), sender.get_position_input_port())
            builder.ExportInput(limiter.GetInputPort("command"), names.command)
            subscriber = builder.AddNamedSystem(f"{instance_name}.status_subscriber", LcmSubscriberSystem.Make(
                channel=ch.status, lcm_type=lcmt_panda_status, lcm=lcm, use_cpp_serializer=True,
                wait_for_message_on_initialization_timeout=timeout))
            receiver = builder.AddNamedSystem(f"{instance_name}.status_receiver", PandaStatusReceiver(n))
            builder.Connect(subscriber.get_output_port(), receiver.get_input_port())
            builder.Connect(receiver.get_position_measured_output_port(), limiter.GetInputPort("measured"))
            # The C++ message is not readable from Python: the watch has a subscriber of its own.
            watched = builder.AddNamedSystem(f"{instance_name}.status_watch_subscriber", LcmSubscriberSystem.Make(
                channel=ch.status, lcm_type=lcmt_panda_status, lcm=lcm))
            builder.Connect(watched.get_output_port(),
                            watch.watch(ch.status, lcmt_panda_status, lambda msg: msg.joint_position,
                                        driver.status_timeout))
            state = builder.AddNamedSystem(f"{instance_name}.state_mux", Multiplexer([n, n]))
            builder.Connect(receiver.get_position_measured_output_port(), state.get_input_port(0))
            builder.Connect(receiver.get_velocity_measured_output_port(), state.get_input_port(1))
            builder.ExportOutput(receiver.get_position_measured_output_port(), names.position_measured)
            builder.ExportOutput(state.get_output_port(), names.state_estimated)
        elif isinstance(driver, BarrettDriver):
            sender = builder.AddNamedSystem(f"{instance_name}.command_sender", BarrettCommandSender(driver.grip_torque))
            publisher = builder.AddNamedSystem(f"{instance_name}.command_publisher", LcmPublisherSystem.Make(
                channel=ch.command, lcm_type=lcmt_barrett_command, lcm=lcm, publish_period=period))
            builder.Connect(sender.get_output_port(), publisher.get_input_port())
            builder.ExportInput(sender.get_input_port(), names.command)
            subscriber = builder.AddNamedSystem(f"{instance_name}.status_subscriber", LcmSubscriberSystem.Make(
                channel=ch.status, lcm_type=lcmt_barrett_status, lcm=lcm,
                wait_for_message_on_initialization_timeout=timeout))
            joints = plant.GetPositionNames(instance, add_model_instance_prefix=False, always_add_suffix=False)
            receiver = builder.AddNamedSystem(f"{instance_name}.status_receiver",
                                              BarrettStatusReceiver(joints, channel=ch.status))
            builder.Connect(subscriber.get_output_port(), receiver.get_input_port())
            builder.ExportOutput(receiver.GetOutputPort("state_measured"), names.state_measured)
            builder.Connect(subscriber.get_output_port(),
                            watch.watch(ch.status, lcmt_barrett_status, lambda msg: msg.joint_position,
                                        driver.status_timeout))
        else:
            raise ScenarioError(f"{key}: no hardware interface for driver {type(driver).__name__}")


def _apply_camera_configs_interface(builder: DiagramBuilder, scenario: Scenario, buses: _Buses,
                                    timeout: float) -> tuple[dict[str, RigidTransform], dict[str, str], dict]:
    """Each camera's image subscriber and decoder; returns X_WC, the channels and the depth-image ports."""
    X_WC, channels, depth_ports = {}, {}, {}
    for cam_name, cam in scenario.cameras.items():
        key = f"cameras.{cam_name}"
        if cam.name != cam_name:
            raise ScenarioError(f"{key}.name: must equal its key, got {cam.name!r}")
        channel = CAMERA_CHANNEL_PREFIX + cam_name
        lcm = buses.find(key, cam.lcm_bus)
        buses.claim(key, cam.lcm_bus, channel)
        subscriber = builder.AddNamedSystem(f"{cam_name}.image_subscriber", LcmSubscriberSystem.Make(
            channel=channel, lcm_type=lcmt_image_array, lcm=lcm, use_cpp_serializer=True,
            wait_for_message_on_initialization_timeout=timeout))
        decoder = builder.AddNamedSystem(f"{cam_name}.image_decoder", LcmImageArrayToImages())
        builder.Connect(subscriber.get_output_port(), decoder.image_array_t_input_port())
        for kind, wanted, image_type, port in (("depth", cam.depth, ImageDepth32F, decoder.depth_image_output_port()),
                                               ("color", cam.rgb, ImageRgba8U, decoder.color_image_output_port())):
            if not wanted:
                continue
            check = builder.AddNamedSystem(f"{cam_name}.{kind}_size_check", ImageSizeCheck(
                image_type, cam.width, cam.height, f"{key} ({kind} on LCM channel {channel})"))
            builder.Connect(port, check.get_input_port())
            builder.ExportOutput(check.get_output_port(), f"{cam_name}.{kind}_image")
            if kind == "depth":
                depth_ports[cam_name] = check.get_output_port()
        X_WC[cam_name] = camera_pose_in_world(cam_name, cam)
        channels[cam_name] = channel
    return X_WC, channels, depth_ports


def build_hardware_interface(scenario: Scenario, lcm: DrakeLcmInterface | None = None, *,
                             channels: Mapping[str, DriverChannels] | None = None,
                             first_message_timeout: float = FIRST_MESSAGE_TIMEOUT,
                             command_period: float = COMMAND_PERIOD,
                             meshcat: Meshcat | None = None) -> HardwareInterface:
    """The hardware interface diagram of ``scenario`` (see the module docstring).

    Args:
        scenario: a loaded scenario (``load_scenario``).
        lcm: one LCM interface for every driver and camera; None: the scenario's ``lcm_buses``.
        channels: per model instance name, channels replacing ``default_channels``.
        first_message_timeout: seconds (wall clock) each subscriber waits for its first
            message when the Simulator initialises; must be > 0 (never an endless wait).
        command_period: seconds between command messages.
        meshcat: stored on the result for the caller.
    """
    if not 0.0 < first_message_timeout < float("inf"):
        raise ValueError(f"first_message_timeout must be a finite number of seconds > 0, got {first_message_timeout}")
    if not command_period > 0.0:
        raise ValueError(f"command_period must be > 0, got {command_period}")
    unknown = set(channels or {}) - set(scenario.model_drivers)
    if unknown:
        raise ScenarioError(f"channels: no driven model named {', '.join(sorted(unknown))}")
    resolved = {name: (channels or {}).get(name) or default_channels(driver)
                for name, driver in scenario.model_drivers.items()}

    plant = directives_plant(scenario)
    table_z = table_top_z(plant, scenario)
    builder = DiagramBuilder()
    buses = _Buses(builder, scenario, lcm)
    _apply_driver_configs_interface(builder, plant, scenario, buses, resolved, first_message_timeout, command_period)
    X_WC, camera_channels, depth_ports = _apply_camera_configs_interface(builder, scenario, buses,
                                                                         first_message_timeout)
    add_perception(builder, scenario, X_WC, table_z, depth_ports[scenario.perception.camera])
    diagram = builder.Build()
    diagram.set_name("usn_drake_hardware_interface")
    return HardwareInterface(diagram=diagram, plant=plant, scenario=scenario, table_z=table_z, X_WC=X_WC,
                             channels=resolved, camera_channels=camera_channels, lcm=lcm, meshcat=meshcat)


def make_station(scenario: Scenario, scenario_path: Path | None = None, meshcat: Meshcat | None = None,
                 hardware: bool = False, *, lcm: DrakeLcmInterface | None = None,
                 first_message_timeout: float | None = None) -> Station | HardwareInterface:
    """One entry, two twins: the simulated station, or (``hardware=True``) its LCM hardware interface.

    Both diagrams export the same ports (``usn_drake.station.ports``), except the
    simulation's ground truth. ``scenario_path`` only matters to the simulation
    (its object); ``lcm`` and ``first_message_timeout`` (None: ``FIRST_MESSAGE_TIMEOUT``)
    only to the hardware interface.
    """
    if hardware:
        return build_hardware_interface(scenario, lcm, meshcat=meshcat,
                                        first_message_timeout=first_message_timeout or FIRST_MESSAGE_TIMEOUT)
    if lcm is not None or first_message_timeout is not None:
        raise ValueError("lcm and first_message_timeout apply to the hardware interface only (hardware=True)")
    return build_station(scenario, scenario_path, meshcat)
