"""The stand-in robot for rehearsing hardware runs (usn_drake.station.loopback_robot) and
`bench hardware`, which runs the hardware interface against it in another process.

The end-to-end test needs UDP multicast on this machine (LCM's udpm with ttl=0), as a
robot's drivers in other processes would; it is skipped, saying so, where there is none.
"""

import numpy as np
import pytest
from pydrake.lcm import DrakeLcm

from usn_drake.station.loopback_robot import command_gaps

from conftest import DEFAULT_SCENARIO


def test_command_gaps_are_measured_between_arrivals():
    gaps = command_gaps([10.0, 10.005, 10.010, 10.100, 10.105])
    assert gaps["commands"] == 5 and gaps["span_s"] == pytest.approx(0.105)
    assert gaps["max_gap_s"] == pytest.approx(0.09) and gaps["gaps_over_expiry"] == 1
    assert gaps["longest_gaps_s"][0] == [pytest.approx(0.09), pytest.approx(0.1)]
    assert command_gaps([])["commands"] == 0 and command_gaps([1.0])["max_gap_s"] is None


def _multicast_works(url: str) -> bool:
    sender, receiver = DrakeLcm(url), DrakeLcm(url)
    got = []
    receiver.Subscribe("USN_DRAKE_PROBE", got.append)
    sender.Publish("USN_DRAKE_PROBE", b"probe")
    for _ in range(20):
        receiver.HandleSubscriptions(50)
        if got:
            return True
    return False


@pytest.mark.slow
def test_run_on_hardware_against_the_loopback_robot_in_another_process(default_scenario):
    """The robot (another process) renders the simulated scene for the cameras and follows the
    commands: the interface's cloud is the simulated camera's, the arm is held where the robot
    said it was, and both drivers were commanded about every 5 ms."""
    from usn_drake.benchmarks.hardware import bench_hardware

    if not _multicast_works("udpm://239.241.129.92:20184?ttl=0"):
        pytest.skip("no UDP multicast on this machine (LCM udpm, ttl=0)")
    result = bench_hardware(DEFAULT_SCENARIO, until="perception")
    assert result["status"] == "perception only"
    assert result["perception_points"] > 20 * default_scenario.perception.min_points   # the object, seen whole
    arm = result["arm_commands"]
    duration = default_scenario.simulation_duration      # held still until then, in real time
    assert arm["commands"] >= 0.8 * duration / 0.005 and result["hand_commands"] >= 0.8 * duration / 0.005
    assert arm["median_gap_s"] == pytest.approx(0.005, abs=0.002)
    np.testing.assert_allclose(result["last_arm_position"]["panda"],
                               default_scenario.model_drivers["panda"].initial_position, atol=1e-12)
    hand = default_scenario.model_drivers["barrett"]
    np.testing.assert_allclose(result["last_hand_command"]["barrett"], [hand.initial_spread, 0, 0, 0])


def _robot_on_memq(default_scenario, name: str, faults):
    """The loopback robot on an in-process bus, no cameras, with a listener for the arm's status,
    and an arm command already waiting (the faults count from the first one)."""
    import time

    from drake import lcmt_panda_command, lcmt_panda_status

    from usn_drake.station.loopback_robot import LoopbackRobot

    robot = LoopbackRobot(default_scenario, {}, lcm_url=f"memq://{name}", faults=faults)
    lcm = robot._bus("default").lcm
    got = []    # (arrival, utime, joints)
    lcm.Subscribe("PANDA_STATUS", lambda data: got.append(
        (time.monotonic(), (m := lcmt_panda_status.decode(data)).utime, list(m.joint_position))))
    command = lcmt_panda_command()
    command.num_joint_position = 7
    command.joint_position = list(default_scenario.model_drivers["panda"].initial_position)
    lcm.Publish("PANDA_COMMAND", command.encode())
    return robot, got


def test_the_loopback_robot_drops_delays_falls_silent_and_reports_nan_as_asked(default_scenario):
    from usn_drake.station.loopback_robot import STATUS_PERIOD, LoopbackFaults

    robot, got = _robot_on_memq(default_scenario, "drop", LoopbackFaults(drop_status=0.5, seed=3))
    robot.run(0.5)
    sent = robot.status_sent + robot.status_dropped
    assert sent >= 0.8 * 2 * 0.5 / STATUS_PERIOD          # the arm's and the hand's, 200 a second each
    assert 0.35 < robot.status_dropped / sent < 0.65 and len(got) < 0.65 * sent / 2

    robot, got = _robot_on_memq(default_scenario, "delay", LoopbackFaults(status_delay=0.03))
    robot.run(0.4)
    late = [arrival - utime * 1e-6 for arrival, utime, _ in got]
    assert len(got) > 40 and min(late) >= 0.029 and np.median(late) < 0.045

    robot, got = _robot_on_memq(default_scenario, "silent", LoopbackFaults(silent_after=0.1))
    robot.run(0.4)
    first = robot.arm_arrivals["panda"][0]
    assert got and max(utime * 1e-6 for _, utime, _ in got) - first <= 0.1 + STATUS_PERIOD
    assert got[-1][0] - first < 0.2                          # nothing after it fell silent

    robot, got = _robot_on_memq(default_scenario, "nan", LoopbackFaults(nan_after=0.05))
    robot.run(0.3)
    assert np.all(np.isfinite(got[0][2])) and np.all(np.isnan(got[-1][2]))
    with pytest.raises(ValueError, match="drop_status must be in"):
        LoopbackFaults(drop_status=1.0)


def _hardware_trial_or_skip(faults):
    from usn_drake.benchmarks.hardware import bench_hardware

    if not _multicast_works("udpm://239.241.129.92:20185?ttl=0"):
        pytest.skip("no UDP multicast on this machine (LCM udpm, ttl=0)")
    return bench_hardware(DEFAULT_SCENARIO, faults=faults)


@pytest.mark.slow
def test_a_hardware_trial_rides_out_dropped_and_late_status_without_a_jump():
    """5 % of the status messages lost and every one 30 ms late: the trial executes, and no arm
    command is further than one limiter step (0.05 s at the top speeds) from the one before."""
    from usn_drake.robots.panda import PANDA_LIMITS
    from usn_drake.station.loopback_robot import LoopbackFaults
    from usn_drake.systems.hardware_guards import LIMIT_HORIZON

    result = _hardware_trial_or_skip(LoopbackFaults(drop_status=0.05, status_delay=0.03))
    assert result["status"] == "executed", result
    assert 0.02 < result["status_dropped"] / (result["status_sent"] + result["status_dropped"]) < 0.08
    top_speed = max(j.velocity for j in PANDA_LIMITS)
    assert 0.0 < result["max_arm_step_rad"]["panda"] <= top_speed * LIMIT_HORIZON + 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("fault,says", [({"silent_after": 3.0}, "no new status for"),
                                        ({"nan_after": 3.0}, "joints that are not finite")])
def test_a_robot_that_falls_silent_or_reports_nan_mid_trial_stops_the_run_naming_the_channel(fault, says):
    from usn_drake.errors import HardwareFault
    from usn_drake.station.loopback_robot import LoopbackFaults

    with pytest.raises(HardwareFault, match=f"(PANDA|BARRETT)_STATUS: .*{says}"):
        _hardware_trial_or_skip(LoopbackFaults(**fault))
