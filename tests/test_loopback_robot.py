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
    from usn_drake.app.bench import bench_hardware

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
