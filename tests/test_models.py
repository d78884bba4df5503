"""The shipped Panda and Barrett models: parse, joints, kinematics, masses."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from usn_drake.robots import barrett as bh
from usn_drake.robots import model_writer, panda

PANDA_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
BARRETT_JOINTS = ["bh_finger1_spread", "bh_finger2_spread"] + [
    f"bh_finger{f}_{part}_joint" for f in (1, 2, 3) for part in ("proximal", "distal")]


def _plant(with_hand=True):
    plant = MultibodyPlant(0.001)
    parser = Parser(plant)
    parser.AddModels(str(model_writer.PANDA_SDF))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0"))
    if with_hand:
        parser.AddModels(str(model_writer.BARRETT_SDF))
        plant.WeldFrames(plant.GetFrameByName("panda_flange"), plant.GetFrameByName("bh_base"),
                         RigidTransform(RotationMatrix.MakeZRotation(bh.ADAPTER_YAW), [0, 0, 0]))
    plant.Finalize()
    return plant


def test_generated_files_are_up_to_date():
    assert model_writer.PANDA_SDF.read_text() == model_writer.panda_sdf()
    assert model_writer.BARRETT_SDF.read_text() == model_writer.barrett_sdf()


def test_models_parse_with_expected_joints():
    plant = _plant()
    names = {plant.get_joint(j).name() for j in plant.GetJointIndices(plant.GetModelInstanceByName("panda"))}
    assert set(PANDA_JOINTS) <= names
    hand = plant.GetModelInstanceByName("barrett_bh282")
    hand_joints = {plant.get_joint(j).name() for j in plant.GetJointIndices(hand)}
    assert set(BARRETT_JOINTS) <= hand_joints
    # 7 arm + 1 shared spread + 3 proximal + 3 distal actuators; finger 2's spread is a mimic.
    assert plant.num_actuators() == 14
    assert plant.num_positions() == 15
    for j, lim in zip(PANDA_JOINTS, panda.PANDA_LIMITS):
        joint = plant.GetJointByName(j)
        assert joint.position_lower_limits()[0] == pytest.approx(lim.lower)
        assert joint.position_upper_limits()[0] == pytest.approx(lim.upper)
        assert joint.velocity_upper_limits()[0] == pytest.approx(lim.velocity)


def test_panda_forward_kinematics_matches_dh():
    plant = _plant(with_hand=False)
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(7)
    configs = [np.zeros(7), panda.PANDA_HOME] + [
        np.array([rng.uniform(l.lower, l.upper) for l in panda.PANDA_LIMITS]) for _ in range(6)]
    for q in configs:
        plant.SetPositions(context, q)
        expected = panda.panda_forward_kinematics(q)
        for i in range(1, 8):
            X = plant.GetFrameByName(f"panda_link{i}").CalcPoseInWorld(context).GetAsMatrix4()
            np.testing.assert_allclose(X, expected[i - 1], atol=1e-6)
        flange = plant.GetFrameByName("panda_flange").CalcPoseInWorld(context).GetAsMatrix4()
        np.testing.assert_allclose(flange[:3, 3], expected[-1][:3, 3], atol=1e-6)


def test_panda_zero_pose_flange_height_is_published_value():
    # At q = 0 the flange sits at x = 0.088, z = 0.333 + 0.316 + 0.384 - 0.107 = 0.926.
    X = panda.panda_forward_kinematics(np.zeros(7))[-1]
    np.testing.assert_allclose(X[:3, 3], [0.088, 0.0, 0.926], atol=1e-9)


@pytest.mark.parametrize("spread,prox,dist", [
    (0.0, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
    (np.pi / 3, [0.5, 0.8, 1.2], [0.9, 1.0, 1.1]),
    (np.pi / 2, [np.pi / 2, 0.3, 2.4], [0.733, 0.2, 0.0]),
    (np.pi, [1.0, 2.0, 0.1], [1.5, 0.4, 0.9]),
])
def test_barrett_fingertips_match_published_dimensions(spread, prox, dist):
    plant = MultibodyPlant(0.001)
    Parser(plant).AddModels(str(model_writer.BARRETT_SDF))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("bh_base"))
    plant.Finalize()
    context = plant.CreateDefaultContext()
    plant.GetJointByName("bh_finger1_spread").set_angle(context, spread)
    plant.GetJointByName("bh_finger2_spread").set_angle(context, spread)
    for f in (1, 2, 3):
        plant.GetJointByName(f"bh_finger{f}_proximal_joint").set_angle(context, prox[f - 1])
        plant.GetJointByName(f"bh_finger{f}_distal_joint").set_angle(context, dist[f - 1])
    palm = plant.GetFrameByName("bh_palm")
    expected = bh.fingertip_positions(spread, np.array(prox), np.array(dist))
    for f in (1, 2, 3):
        tip = plant.GetFrameByName(f"bh_finger{f}_tip").CalcPose(context, palm).translation()
        # The same dimensions; the SDF file keeps 9 significant digits (angles to ~3e-9 rad, times
        # 0.18 m of finger: 6e-10 m, as measured).
        np.testing.assert_allclose(tip, expected[f - 1], atol=1e-8)


def test_barrett_open_hand_reach():
    # Open, unspread: the thumb tip is A1 + A2 + distal = 178 mm out along +y.
    tips = bh.fingertip_positions(0.0, np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(tips[2], [0.0, 0.178, 0.0], atol=1e-9)
    np.testing.assert_allclose(tips[0], [-0.025, -0.178, 0.0], atol=1e-9)
    # Spread pi/3: the three fingers are 120 degrees apart about the palm centre.
    tips = bh.fingertip_positions(np.pi / 3, np.zeros(3), np.zeros(3))
    headings = [bh.finger_heading(f, np.pi / 3) for f in bh.FINGERS]
    assert np.rad2deg(np.ptp(np.unwrap(np.sort(np.mod(headings, 2 * np.pi))))) == pytest.approx(240.0)


def test_barrett_mass_and_palm_frame():
    plant = _plant()
    context = plant.CreateDefaultContext()
    hand = plant.GetModelInstanceByName("barrett_bh282")
    assert plant.CalcTotalMass(context, [hand]) == pytest.approx(1.2, abs=0.05)
    X_FP = plant.GetFrameByName("bh_palm").CalcPose(context, plant.GetFrameByName("panda_flange"))
    # The palm's +z (approach) continues the flange's +z; palm surface 99 mm out.
    np.testing.assert_allclose(X_FP.rotation().matrix()[:, 2], [0, 0, 1], atol=1e-12)
    assert X_FP.translation()[2] == pytest.approx(bh.ADAPTER_THICKNESS + bh.PALM_HEIGHT)


def test_distal_coupling():
    assert bh.coupled_distal(0.0) == pytest.approx(np.deg2rad(42))
    assert bh.coupled_distal(np.deg2rad(140)) == pytest.approx(np.deg2rad(42 + 140 / 3))
