"""A stand-in robot on the LCM bus, in a process of its own: rehearse ``run --hardware`` without one.

It answers the hardware interface (``station.hardware``) as the robot's drivers
and cameras would:

- the Panda reports the joint angles it was last commanded (an ideal
  position-controlled arm; the scenario's ``initial_position`` before the first
  command), with zero velocity;
- the Barrett reports its joints following the last motor command (spread on
  both spread joints, each distal joint coupled to its proximal one as a free
  finger's is);
- every camera publishes the images the simulated station renders at the start
  (the scenario's object where the scenario puts it), as Drake's camera
  publisher sends them: RGBA8 colour and 16-bit millimetre depth, zlib.

Its faults (``LoopbackFaults``) rehearse a robot that misbehaves: status
messages dropped at random or delayed, the robot falling silent mid-trial, or
reporting joints that are not finite.

It also notes when each arm command arrives (wall clock): the gaps between them
are what a real driver's command expiry sees (Drake's Franka driver takes a
command older than its ``expire_sec``, 50 ms in its example, as expired).

A separate process, as real drivers are, and for a reason of its own: Python
handlers on the hardware interface's own ``DrakeLcm`` run inside the
simulator's step with Python's lock released (``systems.background``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import signal
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from drake import lcmt_header, lcmt_image, lcmt_image_array, lcmt_panda_command, lcmt_panda_status
from pydrake.lcm import DrakeLcm, DrakeLcmParams
from pydrake.manipulation import PandaControlMode

from usn_drake.lcmtypes import lcmt_barrett_command
from usn_drake.robots.barrett import coupled_distal
from usn_drake.station.hardware import CAMERA_CHANNEL_PREFIX, default_channels
from usn_drake.station.scenario import BarrettDriver, PandaDriver, Scenario
from usn_drake.systems.barrett_lcm import BARRETT_NUM_MOTORS, barrett_status_message

STATUS_PERIOD = 0.005     # s between status messages (the interface commands at the same rate)
IMAGE_PERIOD = 0.1        # s between camera messages (the interface keeps the latest)
EXPIRY = 0.05             # s: Drake's Franka driver example's expire_sec


def command_gaps(arrivals: list[float], expiry: float = EXPIRY) -> dict:
    """Statistics of the wall-clock gaps between commands that arrived at ``arrivals`` (s)."""
    gaps = np.diff(np.asarray(arrivals, float))
    if len(gaps) == 0:
        return {"commands": len(arrivals), "max_gap_s": None, "gaps_over_expiry": 0, "expiry_s": expiry}
    return {"commands": len(arrivals), "span_s": round(float(arrivals[-1] - arrivals[0]), 3),
            "median_gap_s": round(float(np.median(gaps)), 5), "p99_gap_s": round(float(np.quantile(gaps, 0.99)), 5),
            "max_gap_s": round(float(gaps.max()), 4), "expiry_s": expiry,
            "gaps_over_expiry": int((gaps > expiry).sum()),
            # each as [gap, when it ended, s after the first command], to find it in the run's log
            "longest_gaps_s": [[round(float(gaps[i]), 4), round(float(arrivals[i + 1] - arrivals[0]), 3)]
                               for i in np.argsort(gaps)[::-1][:5]]}


def depth_in_millimetres(depth_m: np.ndarray) -> np.ndarray:
    """float32 metres -> uint16 millimetres, as Drake's RgbdSensor makes them (nothing seen: 65535)."""
    mm = np.where(np.isfinite(depth_m), np.round(depth_m * 1000.0), 65535.0)
    return np.clip(mm, 0, 65535).astype(np.uint16)


def image_array_message(depth: np.ndarray, rgba: np.ndarray) -> lcmt_image_array:
    """A camera's images in Drake's ``lcmt_image_array``, each zlib-compressed as Drake's camera
    publisher sends them: RGBA8 colour, and depth as given, uint16 millimetres (what Drake
    sends) or float32 metres."""
    depth_channel = {np.dtype(np.uint16): lcmt_image.CHANNEL_TYPE_UINT16,
                     np.dtype(np.float32): lcmt_image.CHANNEL_TYPE_FLOAT32}[np.asarray(depth).dtype]
    images = []
    for pixels, pixel_format, channel_type in (
            (np.ascontiguousarray(rgba, np.uint8), lcmt_image.PIXEL_FORMAT_RGBA, lcmt_image.CHANNEL_TYPE_UINT8),
            (np.ascontiguousarray(depth), lcmt_image.PIXEL_FORMAT_DEPTH, depth_channel)):
        raw = pixels.tobytes()
        image = lcmt_image()
        image.header = lcmt_header()
        image.height, image.width = pixels.shape[:2]
        image.row_stride = len(raw) // image.height
        image.data = zlib.compress(raw)
        image.size = len(image.data)
        image.bigendian = False
        image.pixel_format, image.channel_type = pixel_format, channel_type
        image.compression_method = lcmt_image.COMPRESSION_METHOD_ZLIB
        images.append(image)
    msg = lcmt_image_array()
    msg.header = lcmt_header()
    msg.num_images = len(images)
    msg.images = images
    return msg


def rendered_images(scenario: Scenario, scenario_path: Path | None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{camera: (depth in metres, RGBA)} of every camera of the simulated station, the drivers at
    their initial commands."""
    from usn_drake.station.builder import build_station

    station = build_station(scenario, scenario_path)
    context = station.diagram.CreateDefaultContext()
    for name, driver in scenario.model_drivers.items():
        if isinstance(driver, PandaDriver):
            station.diagram.GetInputPort(f"{name}.position").FixValue(context, np.asarray(driver.initial_position))
        else:
            station.diagram.GetInputPort(f"{name}.command").FixValue(
                context, np.array([driver.initial_spread, 0.0, 0.0, 0.0]))
    images = {}
    for cam in scenario.cameras:
        depth = station.diagram.GetOutputPort(f"{cam}.depth_image").Eval(context).data[:, :, 0].copy()
        color = station.diagram.GetOutputPort(f"{cam}.color_image").Eval(context).data.copy()
        images[cam] = (depth, color)
    return images


@dataclass
class _Bus:
    lcm: DrakeLcm
    publish: list = field(default_factory=list)     # (channel, callable -> bytes, period, is a robot status)


@dataclass(frozen=True)
class LoopbackFaults:
    """How the stand-in robot misbehaves (all off by default). Times count from the first arm
    command, so a fault lands in the trial and not before it starts."""

    drop_status: float = 0.0          # fraction of status messages never sent, at random
    status_delay: float = 0.0         # s each status message waits before it goes out
    silent_after: float | None = None  # s: from then on no status at all (the robot stopped)
    nan_after: float | None = None    # s: from then on the joints are reported as NaN
    seed: int = 0

    def __post_init__(self):
        if not 0.0 <= self.drop_status < 1.0:
            raise ValueError(f"drop_status must be in [0, 1), got {self.drop_status}")
        for name in ("status_delay", "silent_after", "nan_after"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a time >= 0 s, got {value}")


class LoopbackRobot:
    """The stand-in robot of ``scenario`` on its LCM buses (``lcm_url`` replaces them all)."""

    def __init__(self, scenario: Scenario, images: dict[str, tuple[np.ndarray, np.ndarray]],
                 lcm_url: str | None = None, faults: LoopbackFaults = LoopbackFaults()):
        self.faults = faults
        self._rng = np.random.default_rng(faults.seed)
        self._delayed: list[tuple[float, DrakeLcm, str, bytes]] = []   # (when, bus, channel, message)
        self.status_sent = self.status_dropped = 0
        self._buses: dict[str, _Bus] = {}
        self._lcm_url = lcm_url
        self._scenario = scenario
        self.arm_arrivals: dict[str, list[float]] = {}
        self.hand_commands = 0
        self._arm_q: dict[str, np.ndarray] = {}
        self.max_arm_step: dict[str, float] = {}   # rad: the largest joint change between two arm commands
        self._hand_motors: dict[str, np.ndarray] = {}
        for name, driver in scenario.model_drivers.items():
            channels = default_channels(driver)
            bus = self._bus(driver.lcm_bus)
            if isinstance(driver, PandaDriver):
                self._arm_q[name] = np.asarray(driver.initial_position, float)
                self.arm_arrivals[name] = []
                self.max_arm_step[name] = 0.0
                bus.lcm.Subscribe(channels.command, lambda data, name=name: self._on_arm(name, data))
                bus.publish.append((channels.status, lambda name=name: self._arm_status(name), STATUS_PERIOD, True))
            elif isinstance(driver, BarrettDriver):
                self._hand_motors[name] = np.array([driver.initial_spread, 0.0, 0.0, 0.0])
                bus.lcm.Subscribe(channels.command, lambda data, name=name: self._on_hand(name, data))
                bus.publish.append((channels.status, lambda name=name: self._hand_status(name), STATUS_PERIOD, True))
        for cam_name, (depth, color) in images.items():
            encoded = image_array_message(depth_in_millimetres(depth), color).encode()   # the same picture each time
            self._bus(scenario.cameras[cam_name].lcm_bus).publish.append(
                (CAMERA_CHANNEL_PREFIX + cam_name, lambda encoded=encoded: encoded, IMAGE_PERIOD, False))

    def _bus(self, name: str) -> _Bus:
        key = "<lcm_url>" if self._lcm_url else name
        if key not in self._buses:
            if self._lcm_url:
                lcm = DrakeLcm(self._lcm_url)
            else:
                lcm = DrakeLcm(self._scenario.lcm_buses.get(name, DrakeLcmParams()))
            self._buses[key] = _Bus(lcm)
        return self._buses[key]

    def _on_arm(self, name: str, data: bytes) -> None:
        self.arm_arrivals[name].append(time.monotonic())
        q = np.asarray(lcmt_panda_command.decode(data).joint_position, float)
        if q.shape == self._arm_q[name].shape:     # anything else is ignored, as a driver would refuse it
            if len(self.arm_arrivals[name]) > 1:
                self.max_arm_step[name] = max(self.max_arm_step[name], float(np.max(np.abs(q - self._arm_q[name]))))
            self._arm_q[name] = q

    def _on_hand(self, name: str, data: bytes) -> None:
        self.hand_commands += 1
        msg = lcmt_barrett_command.decode(data)
        motors = np.asarray(msg.position, float)
        # as a driver would, anything but a whole position command is refused
        if msg.control_mode == lcmt_barrett_command.MODE_POSITION and motors.shape == (BARRETT_NUM_MOTORS,):
            self._hand_motors[name] = motors

    def _arm_status(self, name: str) -> bytes:
        msg = lcmt_panda_status()
        msg.utime = int(time.monotonic() * 1e6)
        msg.num_joints = len(self._arm_q[name])
        zeros = [0.0] * msg.num_joints
        msg.joint_position = [float(x) for x in self._arm_q[name]] if not self._fault_due(self.faults.nan_after) \
            else [math.nan] * msg.num_joints
        msg.joint_position_desired = list(msg.joint_position)
        msg.joint_velocity = msg.joint_velocity_desired = msg.joint_acceleration_desired = zeros
        msg.joint_torque = msg.joint_torque_desired = msg.joint_torque_external = zeros
        msg.control_mode = PandaControlMode.kPosition
        return msg.encode()

    def _hand_status(self, name: str) -> bytes:
        spread, *proximal = self._hand_motors[name]
        distal = [float(coupled_distal(p)) for p in proximal]
        q = [spread, proximal[0], distal[0], spread, proximal[1], distal[1], proximal[2], distal[2]]
        if self._fault_due(self.faults.nan_after):
            q = [math.nan] * len(q)
        return barrett_status_message(q, [0.0] * len(q), self._hand_motors[name], [0.0] * BARRETT_NUM_MOTORS,
                                      int(time.monotonic() * 1e6)).encode()

    def run(self, duration: float = float("inf"), ready=None) -> None:
        """Publish and listen until ``duration`` (s) has passed or SIGINT / SIGTERM comes;
        ``ready()`` is called once everything has been published a first time."""
        stop = []
        previous = {sig: signal.signal(sig, lambda *_: stop.append(True)) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            start = time.monotonic()
            due = {(key, i): start for key, bus in self._buses.items() for i in range(len(bus.publish))}
            announced = False
            while not stop and time.monotonic() - start < duration:
                now = time.monotonic()
                for (key, i), when in due.items():
                    if now >= when:
                        channel, message, period, is_status = self._buses[key].publish[i]
                        if is_status:
                            self._send_status(self._buses[key].lcm, channel, message, now)
                        else:
                            self._buses[key].lcm.Publish(channel, message())
                        due[(key, i)] = max(when + period, now)
                while self._delayed and self._delayed[0][0] <= now:
                    _, lcm, channel, data = self._delayed.pop(0)
                    lcm.Publish(channel, data)
                if not announced and ready is not None:
                    ready()
                    announced = True
                next_due = min([*due.values(), *(d[0] for d in self._delayed[:1])])
                wait_ms = max(0, math.ceil(1000 * (next_due - time.monotonic())))
                for bus in self._buses.values():
                    bus.lcm.HandleSubscriptions(min(wait_ms, 1) if len(self._buses) > 1 else wait_ms)
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)

    def _fault_due(self, after: float | None) -> bool:
        """Whether a fault set to start ``after`` s past the first arm command has started."""
        if after is None:
            return False
        first = next((a[0] for a in self.arm_arrivals.values() if a), None)
        return first is not None and time.monotonic() - first >= after

    def _send_status(self, lcm: DrakeLcm, channel: str, message, now: float) -> None:
        """A robot status, through the faults: silent, dropped, delayed or sent."""
        f = self.faults
        if self._fault_due(f.silent_after) or (f.drop_status > 0.0 and self._rng.random() < f.drop_status):
            self.status_dropped += 1
            return
        self.status_sent += 1
        if f.status_delay > 0.0:
            self._delayed.append((now + f.status_delay, lcm, channel, message()))
        else:
            lcm.Publish(channel, message())

    def report(self) -> dict:
        """The arm commands' gaps (``arm``: the first arm's; ``arms``: each arm's), and the last
        commands received."""
        arms = {name: command_gaps(arrivals) for name, arrivals in self.arm_arrivals.items()}
        return {"arm": next(iter(arms.values()), command_gaps([])), "arms": arms, "hand_commands": self.hand_commands,
                "max_arm_step_rad": dict(self.max_arm_step),
                "faults": dataclasses.asdict(self.faults), "status_sent": self.status_sent,
                "status_dropped": self.status_dropped,
                "last_arm_position": {name: [float(x) for x in q] for name, q in self._arm_q.items()},
                "last_hand_command": {name: [float(x) for x in m] for name, m in self._hand_motors.items()}}


def write_report(path: Path, report: dict) -> None:
    from usn_drake.fileio import write_atomically

    write_atomically(path, json.dumps(report, indent=2) + "\n")
