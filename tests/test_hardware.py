"""The hardware interface: the simulated station's twin over LCM.

Checked against the simulated station (same ports, same images in give the same
cloud out) and against a loopback fake robot on an in-process LCM bus.
"""

import dataclasses
import time
from pathlib import Path

import numpy as np
import pytest
from drake import lcmt_panda_command, lcmt_panda_status
from pydrake.common.value import AbstractValue
from pydrake.lcm import DrakeLcm, DrakeLcmParams
from pydrake.manipulation import PandaControlMode
from pydrake.systems.analysis import Simulator

from usn_drake.lcmtypes import lcmt_barrett_command, lcmt_barrett_status
from usn_drake.station import ports
from usn_drake.station.builder import Station, build_station
from usn_drake.station.hardware import (
    COMMAND_PERIOD,
    DriverChannels,
    HardwareInterface,
    build_hardware_interface,
    make_station,
)
from usn_drake.station.loopback_robot import depth_in_millimetres, image_array_message
from usn_drake.station.scenario import ScenarioError, validate_scenario
from usn_drake.systems.barrett_lcm import BarrettStatusReceiver
from usn_drake.systems.perception import ImageSizeCheck, ImageSizeMismatch

from conftest import DEFAULT_SCENARIO, fixed_context

kFirstMessageTimeout = 0.5  # s; the loopback bus delivers at once, so only a missing message waits
# A failed start waits one timeout per silent subscriber at most (4 here: 2 s); a hang never returns.
kMaxWait = 5.0  # s

# The fake robot's state: distinct, non-round doubles, so a swapped or rounded value shows.
Q_PANDA = np.array([0.1234567, -0.7654321, 0.0312, -2.3456789, 0.0987, 1.5678901, 0.7777777])
V_PANDA = np.array([0.011, -0.022, 0.033, -0.044, 0.055, -0.066, 0.077])
Q_HAND = np.array([0.31, 0.92, 1.03, 0.31, 0.94, 1.05, 0.96, 1.07])
V_HAND = np.array([-0.1, 0.2, -0.3, -0.1, 0.5, -0.6, 0.7, -0.8])
# within one limiter step of Q_PANDA (systems.hardware_guards.CommandLimiter): it goes out as it is
Q_PANDA_COMMAND = np.array([0.2, -0.7, 0.1, -2.3, 0.05, 1.6, 0.7])
BARRETT_COMMAND = np.array([0.6, 0.9, 1.1, 1.3])


@pytest.fixture(scope="module")
def station(default_scenario):
    return build_station(default_scenario, DEFAULT_SCENARIO)


def _port_signature(diagram) -> dict:
    """{(direction, name): (data type, size, value type)} of a diagram's exported ports."""
    sig = {}
    for direction, count, get in (("in", diagram.num_input_ports(), diagram.get_input_port),
                                  ("out", diagram.num_output_ports(), diagram.get_output_port)):
        for i in range(count):
            port = get(i)
            sig[(direction, port.get_name())] = (port.get_data_type(), port.size(), type(port.Allocate()).__name__)
    return sig


class FakeRobot:
    """A Panda, a Barrett and the cameras on the other end of the bus: publishes status messages
    with known values (their layout written out here, independently of the interface's code),
    images as Drake's camera publisher sends them (the loopback robot's encoder; Drake's own
    decoder is the judge), and records every command it receives."""

    def __init__(self, lcm: DrakeLcm, hw: HardwareInterface, record_commands: bool = True):
        self.lcm, self.hw = lcm, hw
        self.panda_commands: list[lcmt_panda_command] = []
        self.barrett_commands: list[lcmt_barrett_command] = []
        if not record_commands:     # see test_on_hardware_the_commands_keep_flowing_while_the_trial_plans
            return
        lcm.Subscribe(hw.channels["panda"].command, lambda data: self.panda_commands.append(
            lcmt_panda_command.decode(data)))
        lcm.Subscribe(hw.channels["barrett"].command, lambda data: self.barrett_commands.append(
            lcmt_barrett_command.decode(data)))

    def publish_panda(self, q, v) -> None:
        msg = lcmt_panda_status()
        msg.utime = 1
        msg.num_joints = 7
        msg.joint_position, msg.joint_velocity = list(q), list(v)
        zeros = [0.0] * 7
        msg.joint_position_desired = msg.joint_velocity_desired = msg.joint_acceleration_desired = zeros
        msg.joint_torque = msg.joint_torque_desired = msg.joint_torque_external = zeros
        msg.control_mode = PandaControlMode.kPosition
        self.lcm.Publish(self.hw.channels["panda"].status, msg.encode())

    def publish_barrett(self, q, v) -> None:
        msg = lcmt_barrett_status()
        msg.utime = 1
        msg.num_joints = 8
        msg.joint_position, msg.joint_velocity = list(q), list(v)
        msg.num_motors = 4
        msg.motor_position = [q[0], q[1], q[4], q[6]]
        msg.motor_torque = [0.0, 1.5, 2.5, 3.5]
        self.lcm.Publish(self.hw.channels["barrett"].status, msg.encode())

    def publish_images(self, depth=None, color=None, camera: str | None = None) -> None:
        """The given images on ``camera``'s channel (None: every camera's); a flat wall 0.7 m
        away in black on the others."""
        for name, channel in self.hw.camera_channels.items():
            cam = self.hw.scenario.cameras[name]
            mine = camera in (None, name)
            d = np.full((cam.height, cam.width), 0.7, np.float32) if depth is None or not mine else depth
            c = np.zeros((cam.height, cam.width, 4), np.uint8) if color is None or not mine else color
            self.lcm.Publish(channel, image_array_message(d, c).encode())


def test_interface_ports_equal_station_ports_minus_sim_only(station, default_scenario):
    hw = build_hardware_interface(default_scenario, DrakeLcm("memq://"))
    expected = {k: v for k, v in _port_signature(station.diagram).items() if k[1] not in ports.SIM_ONLY_PORTS}
    assert _port_signature(hw.diagram) == expected
    assert hw.table_z == station.table_z
    for name, X in station.X_WC.items():
        np.testing.assert_array_equal(hw.X_WC[name].GetAsMatrix4(), X.GetAsMatrix4())


def _loopback(scenario, bus: str) -> tuple[DrakeLcm, HardwareInterface, FakeRobot]:
    """The hardware interface on an in-process bus with the fake robot's status and a flat
    wall in every camera already published."""
    lcm = DrakeLcm(f"memq://{bus}")
    hw = build_hardware_interface(scenario, lcm, first_message_timeout=kFirstMessageTimeout)
    fake = FakeRobot(lcm, hw)
    fake.publish_panda(Q_PANDA, V_PANDA)
    fake.publish_barrett(Q_HAND, V_HAND)
    fake.publish_images()
    return lcm, hw, fake


def test_loopback_fake_robot_gets_commands_and_interface_reports_status(default_scenario):
    lcm, hw, fake = _loopback(default_scenario, "loopback")
    simulator = Simulator(hw.diagram)
    context = simulator.get_mutable_context()
    d = hw.diagram
    d.GetInputPort("panda.position").FixValue(context, Q_PANDA_COMMAND)
    d.GetInputPort("barrett.command").FixValue(context, BARRETT_COMMAND)
    simulator.Initialize()
    # Status: reported exactly (doubles end to end).
    np.testing.assert_array_equal(d.GetOutputPort("panda.position_measured").Eval(context), Q_PANDA)
    np.testing.assert_array_equal(d.GetOutputPort("panda.state_estimated").Eval(context),
                                  np.concatenate([Q_PANDA, V_PANDA]))
    np.testing.assert_array_equal(d.GetOutputPort("barrett.state_measured").Eval(context),
                                  np.concatenate([Q_HAND, V_HAND]))

    simulator.AdvanceTo(4 * COMMAND_PERIOD)
    lcm.HandleSubscriptions(0)
    # Commands: one every COMMAND_PERIOD from t = 0, carrying exactly the inputs.
    assert len(fake.panda_commands) == len(fake.barrett_commands) == 5
    for msg in fake.panda_commands:
        assert msg.control_mode_expected == PandaControlMode.kPosition
        assert msg.num_joint_position == 7 and msg.num_joint_torque == 0
        np.testing.assert_array_equal(msg.joint_position, Q_PANDA_COMMAND)
    for msg in fake.barrett_commands:   # position mode, the scenario's grip on each flexion motor
        assert msg.control_mode == lcmt_barrett_command.MODE_POSITION and msg.num_motors == 4
        np.testing.assert_array_equal(msg.position, BARRETT_COMMAND)
        np.testing.assert_array_equal(msg.velocity, np.zeros(4))
        np.testing.assert_array_equal(msg.torque, [0.0, 5.0, 5.0, 5.0])
    assert [m.utime for m in fake.barrett_commands] == [round(i * COMMAND_PERIOD * 1e6) for i in range(5)]

    # A new status reaches the ports while the diagram runs.
    fake.publish_panda(Q_PANDA[::-1], -V_PANDA)
    fake.publish_barrett(-Q_HAND, V_HAND[::-1])
    simulator.AdvanceTo(6 * COMMAND_PERIOD)
    np.testing.assert_array_equal(d.GetOutputPort("panda.state_estimated").Eval(context),
                                  np.concatenate([Q_PANDA[::-1], -V_PANDA]))
    np.testing.assert_array_equal(d.GetOutputPort("barrett.state_measured").Eval(context),
                                  np.concatenate([-Q_HAND, V_HAND[::-1]]))


@pytest.fixture(scope="module")
def rendered(station, default_scenario):
    """The simulated perception camera's images and object cloud at the initial pose."""
    context = fixed_context(station)
    cam = default_scenario.perception.camera
    depth = station.diagram.GetOutputPort(f"{cam}.depth_image").Eval(context)
    color = station.diagram.GetOutputPort(f"{cam}.color_image").Eval(context)
    return depth.data[:, :, 0].copy(), color.data.copy(), station.diagram.GetOutputPort("object_cloud").Eval(
        context).xyzs().copy()


# Drake's RgbdSensor publishes depth in whole millimetres: a pixel is off by at most 0.5 mm
# (plus float32 rounding of the metres), and the cloud's centre moves by less than that.
kDepthQuantum = 0.5e-3 + 1e-6  # m
kCloudCentreTolerance = 1e-3   # m
kCloudSizeTolerance = 0.02     # fraction of points gained or lost at the segmentation's edges


@pytest.mark.parametrize("encoding", ["float32_metres", "uint16_millimetres"])
def test_same_images_give_the_same_cloud_as_the_simulated_station(station, default_scenario, rendered, encoding):
    depth, color, cloud_sim = rendered
    lcm = DrakeLcm(f"memq://images_{encoding}")
    hw = build_hardware_interface(default_scenario, lcm, first_message_timeout=kFirstMessageTimeout)
    fake = FakeRobot(lcm, hw)
    fake.publish_panda(Q_PANDA, V_PANDA)
    fake.publish_barrett(Q_HAND, V_HAND)
    cam = default_scenario.perception.camera
    fake.publish_images(depth if encoding == "float32_metres" else depth_in_millimetres(depth), color, camera=cam)
    simulator = Simulator(hw.diagram)
    context = simulator.get_mutable_context()
    hw.diagram.GetInputPort("panda.position").FixValue(context, Q_PANDA)
    hw.diagram.GetInputPort("barrett.command").FixValue(context, np.zeros(4))
    simulator.Initialize()
    got_depth = hw.diagram.GetOutputPort(f"{cam}.depth_image").Eval(context).data[:, :, 0]
    cloud_hw = hw.diagram.GetOutputPort("object_cloud").Eval(context).xyzs()
    np.testing.assert_array_equal(hw.diagram.GetOutputPort(f"{cam}.color_image").Eval(context).data, color)
    np.testing.assert_array_equal(hw.diagram.GetOutputPort("camera_pose").Eval(context).GetAsMatrix4(),
                                  station.X_WC[cam].GetAsMatrix4())
    assert cloud_sim.shape[1] >= 500
    if encoding == "float32_metres":  # lossless: the very same cloud
        np.testing.assert_array_equal(got_depth, depth)
        np.testing.assert_array_equal(cloud_hw, cloud_sim)
    else:
        seen = np.isfinite(depth)
        assert np.max(np.abs(got_depth[seen] - depth[seen])) <= kDepthQuantum
        assert abs(cloud_hw.shape[1] - cloud_sim.shape[1]) <= kCloudSizeTolerance * cloud_sim.shape[1]
        np.testing.assert_allclose(cloud_hw.mean(axis=1), cloud_sim.mean(axis=1), atol=kCloudCentreTolerance)


def test_no_robot_bounded_wait_then_a_clear_error(default_scenario):
    lcm = DrakeLcm("memq://silent_panda")
    hw = build_hardware_interface(default_scenario, lcm, first_message_timeout=kFirstMessageTimeout)
    fake = FakeRobot(lcm, hw)
    fake.publish_barrett(Q_HAND, V_HAND)
    fake.publish_images()  # everything but the Panda answers
    simulator = Simulator(hw.diagram)
    context = simulator.get_mutable_context()
    hw.diagram.GetInputPort("panda.position").FixValue(context, Q_PANDA_COMMAND)
    hw.diagram.GetInputPort("barrett.command").FixValue(context, BARRETT_COMMAND)
    start = time.monotonic()
    with pytest.raises(RuntimeError, match="Timed out without receiving any message on channel PANDA_STATUS"):
        simulator.Initialize()
    assert time.monotonic() - start < kMaxWait

    # Nobody at all: still bounded, still an error.
    hw = build_hardware_interface(default_scenario, DrakeLcm("memq://nobody"),
                                  first_message_timeout=kFirstMessageTimeout)
    start = time.monotonic()
    with pytest.raises(RuntimeError, match="Timed out without receiving any message"):
        Simulator(hw.diagram).Initialize()
    assert time.monotonic() - start < kMaxWait


def test_hand_state_is_never_made_up(default_scenario):
    hw = build_hardware_interface(default_scenario, DrakeLcm("memq://"))
    context = hw.diagram.CreateDefaultContext()  # not initialised: no status yet
    with pytest.raises(RuntimeError, match="no lcmt_barrett_status received on BARRETT_STATUS"):
        hw.diagram.GetOutputPort("barrett.state_measured").Eval(context)
    receiver = BarrettStatusReceiver([f"j{i}" for i in range(8)])
    receiver_context = receiver.CreateDefaultContext()
    msg = lcmt_barrett_status()
    msg.num_joints = 7
    msg.joint_position = msg.joint_velocity = [0.0] * 7
    receiver.get_input_port().FixValue(receiver_context, msg)
    with pytest.raises(RuntimeError, match="reports 7 joints, the hand model has 8"):
        receiver.GetOutputPort("state_measured").Eval(receiver_context)
    msg.num_joints = 8
    msg.joint_position, msg.joint_velocity = [0.0] * 7 + [float("nan")], [0.0] * 8
    receiver.get_input_port().FixValue(receiver_context, msg)
    with pytest.raises(RuntimeError, match="not finite"):
        receiver.GetOutputPort("state_measured").Eval(receiver_context)


def test_channels_buses_and_one_entry_for_both_twins(default_scenario, station):
    # Channels: Drake-like defaults, overridable per model; a clash on one bus is refused.
    hw = build_hardware_interface(default_scenario, DrakeLcm("memq://"),
                                  channels={"barrett": DriverChannels("BH_CMD", "BH_STATUS")})
    assert hw.channels["panda"] == DriverChannels("PANDA_COMMAND", "PANDA_STATUS")
    assert hw.channels["barrett"] == DriverChannels("BH_CMD", "BH_STATUS")
    assert hw.camera_channels["camera_left"] == "DRAKE_RGBD_CAMERA_IMAGES_camera_left"
    with pytest.raises(ScenarioError, match="PANDA_STATUS.*already used by model_drivers.panda"):
        build_hardware_interface(default_scenario, DrakeLcm("memq://"),
                                 channels={"barrett": DriverChannels("BH_CMD", "PANDA_STATUS")})
    # Each driver's lcm_bus names its bus in lcm_buses (no override).
    drivers = dict(default_scenario.model_drivers)
    drivers["barrett"] = dataclasses.replace(drivers["barrett"], lcm_bus="hand")
    scenario = dataclasses.replace(default_scenario, model_drivers=drivers, lcm_buses={
        "default": DrakeLcmParams(lcm_url="memq://"), "hand": DrakeLcmParams(lcm_url="memq://")})
    validate_scenario(scenario, Path("overlay.yaml"))  # a named bus is accepted now
    hw = build_hardware_interface(scenario)
    assert isinstance(hw, HardwareInterface) and hw.lcm is None
    with pytest.raises(ScenarioError, match="no LCM bus named 'hand'"):
        validate_scenario(dataclasses.replace(scenario, lcm_buses={}), Path("overlay.yaml"))
    # One entry, two twins.
    assert isinstance(make_station(default_scenario, hardware=True, lcm=DrakeLcm("memq://")), HardwareInterface)
    assert isinstance(make_station(default_scenario, DEFAULT_SCENARIO), Station)


def test_cli_without_a_robot_stops_with_a_message_naming_the_channel(tmp_path, capsys):
    """`run --hardware` with nothing on the bus: after the first-message wait (10 s by default,
    0.5 s asked here), a user error naming the silent channel and what to check, exit 2, no
    traceback, no result folder."""
    from usn_drake.cli import main

    silent = tmp_path / "silent_bus.yaml"
    silent.write_text("lcm_buses:\n  default:\n    lcm_url: memq://nobody_here\n")
    out = tmp_path / "o"
    start = time.monotonic()
    assert main(["run", str(DEFAULT_SCENARIO), str(silent), "--hardware", "--until", "perception",
                 "--first-message-timeout", str(kFirstMessageTimeout), "--out", str(out), "--quiet"]) == 2
    assert time.monotonic() - start < 8.0    # the default 10 s would not be done yet
    err = capsys.readouterr().err
    assert "--hardware: Timed out without receiving any message on channel PANDA_STATUS" in err
    assert "LCM driver running" in err and "Traceback" not in err
    assert not out.exists()


def test_first_message_timeout_is_refused_without_hardware(default_scenario, tmp_path):
    """A simulation waits for no message: the option would be ignored without a word."""
    from usn_drake.app.trial_run import run_scenario

    with pytest.raises(ValueError, match="first_message_timeout applies to the hardware interface only"):
        run_scenario(default_scenario, DEFAULT_SCENARIO, tmp_path / "run", until="perception",
                     first_message_timeout=1.0)
    assert not (tmp_path / "run").exists()


def test_cli_reports_an_image_of_the_wrong_size_as_a_user_error(tmp_path, capsys, monkeypatch):
    """The size check runs deep in the diagram; at the command line it is a message naming the
    camera and both sizes, exit 2, no traceback (the check itself is tested below)."""
    import usn_drake.app.trial_run as trial_run
    from usn_drake.cli import main

    def camera_of_another_size(*args, **kwargs):
        raise ImageSizeMismatch("cameras.cam (depth on LCM channel X): the image is 320 x 240 pixels, the "
                                "scenario's camera 640 x 480 (width x height)")

    monkeypatch.setattr(trial_run, "run_with_options", camera_of_another_size)
    out = tmp_path / "o"
    assert main(["run", str(DEFAULT_SCENARIO), "--hardware", "--until", "perception", "--out", str(out),
                 "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "--hardware: cameras.cam (depth on LCM channel X): the image is 320 x 240 pixels" in err
    assert "Traceback" not in err


def test_a_message_without_an_image_of_a_kind_says_so():
    """An LCM image array without a depth (or colour) image decodes to 0 x 0 pixels: the error says
    the image is missing rather than that it is 0 x 0."""
    from pydrake.systems.sensors import ImageDepth32F

    check = ImageSizeCheck(ImageDepth32F, 640, 480, "cameras.cam (depth)")
    context = check.CreateDefaultContext()
    check.get_input_port().FixValue(context, ImageDepth32F())
    with pytest.raises(ImageSizeMismatch, match=r"cameras.cam \(depth\): the message holds no image of this kind"):
        check.get_output_port().Eval(context)
    check.get_input_port().FixValue(context, ImageDepth32F(640, 480))
    assert check.get_output_port().Eval(context).width() == 640


def test_the_arm_is_first_commanded_to_stay_where_it_is(default_scenario, station, rendered, tmp_path):
    """A real Panda may stand anywhere: until the motion starts, the trial (and a run stopped
    after the picture) commands the position it reports, never the scenario's initial one."""
    from usn_drake.app.trial import build_trial
    from usn_drake.app.trial_run import run_scenario
    from usn_drake.completion.sampler import ShapeCompleter

    assert not np.allclose(Q_PANDA, default_scenario.model_drivers["panda"].initial_position)
    lcm = DrakeLcm("memq://arm_stays")
    trial = build_trial(default_scenario, DEFAULT_SCENARIO, hardware=True, lcm=lcm,
                        completer=ShapeCompleter.from_checkpoint("usn"))
    fake = FakeRobot(lcm, trial.station)
    fake.publish_panda(Q_PANDA, V_PANDA)
    fake.publish_barrett(Q_HAND, V_HAND)
    fake.publish_images()
    simulator = Simulator(trial.diagram)
    simulator.Initialize()
    fake.publish_panda(Q_PANDA + 0.1, V_PANDA)   # it moves after the start: the hold does not follow
    simulator.AdvanceTo(3 * COMMAND_PERIOD)
    lcm.HandleSubscriptions(0)
    assert len(fake.panda_commands) >= 3
    for msg in fake.panda_commands:
        np.testing.assert_array_equal(msg.joint_position, Q_PANDA)

    depth, color, _ = rendered
    default_scenario = _patient(default_scenario)
    lcm = DrakeLcm("memq://arm_stays_perception")
    fake = FakeRobot(lcm, build_hardware_interface(default_scenario, lcm))
    fake.publish_panda(Q_PANDA, V_PANDA)
    fake.publish_barrett(Q_HAND, V_HAND)
    fake.publish_images(depth, color, camera=default_scenario.perception.camera)
    run_scenario(default_scenario, DEFAULT_SCENARIO, tmp_path / "run", until="perception", hardware=True, lcm=lcm)
    lcm.HandleSubscriptions(0)
    assert len(fake.panda_commands) >= 3
    for msg in fake.panda_commands:
        np.testing.assert_array_equal(msg.joint_position, Q_PANDA)


def test_images_of_another_size_than_the_scenario_camera_are_refused(default_scenario):
    """Turned into a cloud, they would use the wrong intrinsics without a word."""
    lcm, hw, fake = _loopback(default_scenario, "small_images")
    cam = default_scenario.perception.camera
    config = default_scenario.cameras[cam]
    assert (config.width, config.height) != (320, 240)
    lcm.Publish(hw.camera_channels[cam], image_array_message(np.full((240, 320), 0.7, np.float32),
                                                             np.zeros((240, 320, 4), np.uint8)).encode())
    simulator = Simulator(hw.diagram)
    context = simulator.get_mutable_context()
    hw.diagram.GetInputPort("panda.position").FixValue(context, Q_PANDA)
    hw.diagram.GetInputPort("barrett.command").FixValue(context, np.zeros(4))
    simulator.Initialize()
    expected = (f"cameras.{cam} (depth on LCM channel DRAKE_RGBD_CAMERA_IMAGES_{cam}): the image is 320 x 240 "
                f"pixels, the scenario's camera {config.width} x {config.height}")
    with pytest.raises(ImageSizeMismatch, match=expected.replace("(", r"\(").replace(")", r"\)")):
        hw.diagram.GetOutputPort("object_cloud").Eval(context)
    with pytest.raises(ImageSizeMismatch, match="color on LCM channel"):
        hw.diagram.GetOutputPort(f"{cam}.color_image").Eval(context)


def _patient(scenario):
    """``scenario`` with drivers that wait for ever for a new status: the fake robot publishes once."""
    drivers = {k: dataclasses.replace(d, status_timeout=1e9) for k, d in scenario.model_drivers.items()}
    return dataclasses.replace(scenario, model_drivers=drivers)


def _robot_that_answers_once(scenario, rendered, bus: str):
    """An in-process bus where the fake robot has published its status and the rendered scene
    once; returns the bus and a Drake subscriber counting the arm's commands."""
    from pydrake.systems.lcm import LcmSubscriberSystem

    depth, color, _ = rendered
    lcm = DrakeLcm(f"memq://{bus}")
    hw = build_hardware_interface(scenario, lcm)
    fake = FakeRobot(lcm, hw, record_commands=False)
    commands = LcmSubscriberSystem.Make(hw.channels["panda"].command, lcmt_panda_command, lcm)
    fake.publish_panda(Q_PANDA, V_PANDA)
    fake.publish_barrett(Q_HAND, V_HAND)
    fake.publish_images(depth, color, camera=scenario.perception.camera)
    return lcm, commands


def test_on_hardware_the_commands_keep_flowing_while_the_trial_plans(default_scenario, rendered, tmp_path):
    """Completion, ranking and motion planning take seconds: on hardware they run beside the
    diagram, which keeps stepping (and commanding the arm to hold) in real time meanwhile; the
    motion starts once its plan is ready. (In the events themselves, as in simulation, simulated
    time would not move and no command would go out until the plan was made.)

    The commands are counted by Drake's LcmSubscriberSystem, not by a Python handler on the bus:
    Drake calls those from inside AdvanceTo with Python's lock released."""

    from usn_drake.app.trial_run import run_scenario

    default_scenario = _patient(default_scenario)
    lcm, commands = _robot_that_answers_once(default_scenario, rendered, "keeps_flowing")
    start = time.monotonic()
    run = run_scenario(default_scenario, DEFAULT_SCENARIO, tmp_path / "run", until="planning", hardware=True, lcm=lcm)
    wall = time.monotonic() - start
    lcm.HandleSubscriptions(0)
    result = run.result
    assert result["status"] == "planned", result
    settle, motion_start = default_scenario.perception.settle_time, result["stages"][0]["start"]
    planning_wall = run.timings["completion"] + run.timings["grasp_evaluation"] + run.timings["motion_planning"]
    assert planning_wall > 1.0 and motion_start - settle > 0.5 * planning_wall    # time moved on meanwhile
    assert motion_start < settle + wall + 1.0
    last = AbstractValue.Make(lcmt_panda_command())
    count = commands.WaitForMessage(0, last, timeout=1.0)
    assert count >= 0.9 * motion_start / COMMAND_PERIOD     # 200 a second all along, planning included
    assert last.get_value().utime >= int((motion_start - 0.1) * 1e6)    # the run stops as the plan is ready
    np.testing.assert_array_equal(last.get_value().joint_position, Q_PANDA)    # holding still

def test_a_plan_later_than_its_timeout_fails_the_trial_with_the_arm_held(default_scenario, rendered, tmp_path):
    """The watchdog: planning that takes longer than ``trial.plan_timeout`` ends the hardware trial
    as a failure (``plan_late``) with its files written; the arm was told to hold all along."""

    from usn_drake.app.trial_run import run_scenario

    scenario = _patient(default_scenario)
    scenario = dataclasses.replace(scenario, trial=dataclasses.replace(scenario.trial, plan_timeout=0.2))
    lcm, commands = _robot_that_answers_once(scenario, rendered, "plan_late")
    run = run_scenario(scenario, DEFAULT_SCENARIO, tmp_path / "run", hardware=True, lcm=lcm)
    lcm.HandleSubscriptions(0)
    result = run.result
    assert result["status"] == "failure" and result["reason"] == "plan_late" and result["stage"] == "planning"
    assert "trial.plan_timeout = 0.2 s" in result["plan_failure"] and result["planning_wall_s"] < 5.0
    assert (tmp_path / "run" / "result.json").exists()
    last = AbstractValue.Make(lcmt_panda_command())
    assert commands.WaitForMessage(0, last, timeout=1.0) > 0
    np.testing.assert_array_equal(last.get_value().joint_position, Q_PANDA)    # held where it stood
