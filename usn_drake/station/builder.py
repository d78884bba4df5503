"""Builds the station diagram from a scenario.

Build order follows Drake's hardware_sim: AddMultibodyPlant -> directives ->
object -> driver gains -> Finalize -> LCM buses -> drivers -> cameras ->
perception -> visualisation -> Build. The diagram exports:

- ``panda.position`` (7): commanded joint positions; ``barrett.command`` (4):
  spread and three flexion motor angles (rad);
- ``panda.position_measured`` (7), ``panda.state_estimated`` (14),
  ``barrett.state_measured`` (the hand's joint positions and velocities);
- ``object_cloud`` (world-frame PointCloud of the perception camera),
  ``camera_pose`` (its RigidTransform), ``{camera}.depth_image`` / ``{camera}.color_image``;
- simulation only (ground truth, no hardware twin): ``plant_state``,
  ``body_poses``, ``query_object``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant
from pydrake.perception import DepthImageToPointCloud
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.lcm import ApplyLcmBusConfig
from pydrake.systems.primitives import ConstantValueSource, Demultiplexer, StateInterpolatorWithDiscreteDerivative
from pydrake.systems.sensors import ApplyCameraConfig, PixelType
from pydrake.visualization import ApplyVisualizationConfig

from usn_drake.data.object_model import ObjectModel, ObjectModelOptions, build_object_model
from usn_drake.data.ycb import load_ycb
from usn_drake.data.ycb_masses import published_mass
from usn_drake.geometry.clouds import transform_points
from usn_drake.scene.models import (  # noqa: F401 (re-exported)
    MODELS_DIR,
    actuated_joint_names,
    add_directive_models,
    configure_barrett,
    make_parser,
    set_pd_gains,
    table_top_z,
)
from usn_drake.station import ports
from usn_drake.station.scenario import BarrettDriver, PandaDriver, Scenario, ScenarioError, object_display_name
from usn_drake.systems.drivers import BarrettMotorsToDesiredState, GravityCompensation
from usn_drake.systems.perception import ObjectCloudSegmenter

DROP_HEIGHT = 0.001  # the object starts 1 mm above the table, never inside it


@dataclass
class Station:
    diagram: Diagram
    plant: MultibodyPlant
    scenario: Scenario
    object_model: ObjectModel
    object_mesh: trimesh.Trimesh          # in the object frame
    X_WO: RigidTransform                  # the object's initial pose
    X_WC: dict[str, RigidTransform] = field(default_factory=dict)  # depth sensor poses
    meshcat: Meshcat | None = None
    table_z: float = 0.0                  # world height of the table top (from scenario.table_frame)
    scene_graph: object = None
    simulated = True                      # the ground truth (object, its pose) is known

    def object_mesh_in_world(self) -> trimesh.Trimesh:
        out = self.object_mesh.copy()
        out.apply_transform(self.X_WO.GetAsMatrix4())
        return out


def load_object_mesh(scenario: Scenario, scenario_path: Path | None) -> tuple[str, trimesh.Trimesh]:
    o = scenario.object
    if o.source == "ycb":
        return o.name, load_ycb(o.name)
    from usn_drake.data.user_meshes import load_mesh_object
    from usn_drake.errors import DatasetError

    path = Path(o.mesh_file)  # made absolute by load_scenario
    try:
        mesh = load_mesh_object(path)
    except DatasetError as exc:
        raise ScenarioError(f"object.mesh_file: {exc}") from None
    return object_display_name(scenario), mesh


def add_scenario_plant(builder: DiagramBuilder, scenario: Scenario):
    """The plant (``scenario.plant_config``), its scene graph and the directives' models."""
    plant, scene_graph = AddMultibodyPlant(scenario.plant_config, builder)
    return plant, scene_graph, add_directive_models(plant, scenario)


def directives_plant(scenario: Scenario) -> MultibodyPlant:
    """The directives' models alone (no object), finalised: the table's height and the joints'
    names where there is no simulated station (the hardware twin)."""
    plant, _, _ = add_scenario_plant(DiagramBuilder(), scenario)
    plant.Finalize()
    return plant


def object_mass(scenario: Scenario, name: str) -> float | None:
    """``object.mass`` if set; else a YCB object's published mass; else None (density x volume)."""
    if scenario.object.mass:
        return scenario.object.mass
    return published_mass(name) if scenario.object.source == "ycb" else None


def mass_source(scenario: Scenario, name: str) -> str:
    """Where ``object_mass`` comes from: "scenario", "published" or "density" (x volume)."""
    if scenario.object.mass:
        return "scenario"
    return "published" if object_mass(scenario, name) is not None else "density"


def _add_object(plant: MultibodyPlant, parser: Parser, scenario: Scenario, scenario_path: Path | None):
    name, mesh = load_object_mesh(scenario, scenario_path)
    o = scenario.object
    model = build_object_model(name, mesh, ObjectModelOptions(
        mass=object_mass(scenario, name), density=o.density, friction=o.friction,
        hydroelastic_modulus=o.hydroelastic_modulus))
    (object_instance,) = parser.AddModels(str(model.sdf_path))
    return model, mesh, plant.GetBodyByName("object", object_instance)


def _apply_prefinalize_driver_configs(plant: MultibodyPlant, scenario: Scenario) -> dict:
    """Gains and initial joint angles of each driven model (before Finalize)."""
    instances = {}
    for instance_name, driver in scenario.model_drivers.items():
        if not plant.HasModelInstanceNamed(instance_name):
            raise ScenarioError(f"model_drivers.{instance_name}: no model instance of that name in directives")
        instance = plant.GetModelInstanceByName(instance_name)
        instances[instance_name] = instance
        if isinstance(driver, PandaDriver):
            set_pd_gains(plant, instance, driver.kp, driver.kd)
            for j, q in zip(actuated_joint_names(plant, instance), driver.initial_position):
                plant.GetJointByName(j, instance).set_default_angle(q)
        elif isinstance(driver, BarrettDriver):
            joints = configure_barrett(plant, instance, driver)
            q0 = BarrettMotorsToDesiredState(joints).joint_targets(np.array([driver.initial_spread, 0, 0, 0]))
            for j, q in zip(joints, q0):
                plant.GetJointByName(j, instance).set_default_angle(q)
            mimic = plant.GetJointByName("bh_finger2_spread", instance)
            mimic.set_default_angle(driver.initial_spread)
    return instances


def _apply_driver_configs_sim(builder: DiagramBuilder, plant: MultibodyPlant, scenario: Scenario,
                              instances: dict) -> None:
    """Simulated drivers: the plant's implicit PD plus gravity compensation, exported with the
    same port names as the hardware interface (``usn_drake.station.ports``)."""
    dt = scenario.plant_config.time_step
    for instance_name, driver in scenario.model_drivers.items():
        instance = instances[instance_name]
        names = ports.driver_port_names(instance_name, driver)
        if isinstance(driver, PandaDriver):
            interp = builder.AddNamedSystem(f"{instance_name}.interpolator",
                                            StateInterpolatorWithDiscreteDerivative(7, dt, True))
            builder.Connect(interp.get_output_port(), plant.get_desired_state_input_port(instance))
            builder.ExportInput(interp.get_input_port(), names.command)
            nq = plant.num_positions(instance)
            state = plant.get_state_output_port(instance)
            positions = builder.AddNamedSystem(f"{instance_name}.position_selector",
                                               Demultiplexer([nq, plant.num_velocities(instance)]))
            builder.Connect(state, positions.get_input_port())
            builder.ExportOutput(positions.get_output_port(0), names.position_measured)
            builder.ExportOutput(state, names.state_estimated)
        else:
            hand = builder.AddNamedSystem(f"{instance_name}.motors",
                                          BarrettMotorsToDesiredState(actuated_joint_names(plant, instance)))
            builder.Connect(hand.get_output_port(), plant.get_desired_state_input_port(instance))
            builder.ExportInput(hand.get_input_port(), names.command)
            builder.ExportOutput(plant.get_state_output_port(instance), names.state_measured)
    # One gravity computation for the whole plant, one torque output per driven instance.
    driven = [instances[name] for name in scenario.model_drivers]
    gravity = builder.AddNamedSystem("gravity_compensation", GravityCompensation(plant, driven))
    builder.Connect(plant.get_state_output_port(), gravity.get_input_port())
    for i, instance in enumerate(driven):
        builder.Connect(gravity.get_output_port(i), plant.get_actuation_input_port(instance))


def _remove_image_publishers(builder: DiagramBuilder, cam_name: str) -> None:
    """ApplyCameraConfig always adds an LCM image publisher, which renders every camera at its
    fps (about 40 % of the simulation's wall time here); a simulated trial only needs the
    perception camera's image once, on demand."""
    for system in list(builder.GetSystems()):
        if system.get_name() in (f"image_to_lcm_{cam_name}",
                                 f"LcmPublisherSystem(DRAKE_RGBD_CAMERA_IMAGES_{cam_name})"):
            builder.RemoveSystem(system)


def _camera_buses(builder: DiagramBuilder, scenario: Scenario, lcm_buses):
    """The LCM the cameras are wired to. Without configured buses and with image publishing off,
    Drake's null bus (no LCM at all): Drake would otherwise open a UDP multicast LCM per camera
    (4 sockets and 8 pipes a station) that nothing uses, and since pydrake never frees a diagram
    holding a Python system, those descriptors ran out in long runs of trials."""
    if lcm_buses is not None or scenario.perception.publish_camera_images:
        return lcm_buses
    return ApplyLcmBusConfig({"default": None}, builder)


def _apply_camera_configs(builder: DiagramBuilder, plant, scene_graph, scenario: Scenario,
                          lcm_buses) -> dict[str, RigidTransform]:
    X_WC: dict[str, RigidTransform] = {}
    for cam_name, cam in scenario.cameras.items():
        if cam.name != cam_name:
            raise ScenarioError(f"cameras.{cam_name}.name: must equal its key, got {cam.name!r}")
        try:
            ApplyCameraConfig(config=cam, builder=builder, lcm_buses=lcm_buses, plant=plant,
                              scene_graph=scene_graph)
        except Exception as exc:
            raise ScenarioError(f"cameras.{cam_name}: {exc}") from None
        if not scenario.perception.publish_camera_images:
            _remove_image_publishers(builder, cam_name)
        sensor = builder.GetSubsystemByName(f"rgbd_sensor_{cam_name}")
        if cam.depth:
            builder.ExportOutput(sensor.GetOutputPort("depth_image_32f"), f"{cam_name}.depth_image")
        if cam.rgb:
            builder.ExportOutput(sensor.GetOutputPort("color_image"), f"{cam_name}.color_image")
        X_WC[cam_name] = camera_pose_in_world(cam_name, cam)
    return X_WC


def camera_pose_in_world(cam_name: str, cam) -> RigidTransform:
    """X_WC of a world-fixed camera's depth sensor, from its CameraConfig (X_PB then X_BD)."""
    if cam.X_PB.base_frame not in (None, "", "world"):
        raise ScenarioError(f"cameras.{cam_name}.X_PB.base_frame: only world-fixed cameras are supported")
    return cam.X_PB.GetDeterministicValue() @ cam.X_BD.GetDeterministicValue()


def add_perception(builder: DiagramBuilder, scenario: Scenario, X_WC: dict, table_z: float,
                    depth_image) -> None:
    """Depth image -> world-frame cloud -> the object's points (``object_cloud``), and the
    perception camera's pose (``camera_pose``). ``depth_image`` is the perception camera's
    ImageDepth32F output port: the rendered one in simulation, the decoded LCM one on hardware."""
    p = scenario.perception
    cam = scenario.cameras[p.camera]
    _, depth_camera = cam.MakeCameras()
    to_cloud = builder.AddNamedSystem("depth_to_cloud", DepthImageToPointCloud(
        depth_camera.core().intrinsics(), PixelType.kDepth32F))
    builder.Connect(depth_image, to_cloud.depth_image_input_port())
    pose_source = builder.AddNamedSystem("camera_pose", ConstantValueSource(AbstractValue.Make(X_WC[p.camera])))
    builder.Connect(pose_source.get_output_port(), to_cloud.camera_pose_input_port())
    segmenter = builder.AddNamedSystem("object_segmenter", ObjectCloudSegmenter(
        p.workspace_min, p.workspace_max, table_z, p.table_margin))
    builder.Connect(to_cloud.point_cloud_output_port(), segmenter.get_input_port())
    builder.ExportOutput(segmenter.get_output_port(), "object_cloud")
    builder.ExportOutput(pose_source.get_output_port(), "camera_pose")


def build_station(scenario: Scenario, scenario_path: Path | None = None,
                  meshcat: Meshcat | None = None) -> Station:
    """The simulated station, one stage per helper (Drake's hardware_sim order)."""
    builder = DiagramBuilder()
    plant, scene_graph, parser = add_scenario_plant(builder, scenario)
    model, mesh, object_body = _add_object(plant, parser, scenario, scenario_path)
    instances = _apply_prefinalize_driver_configs(plant, scenario)
    plant.Finalize()
    table_z = table_top_z(plant, scenario)
    o = scenario.object
    X_WO = RigidTransform(RollPitchYaw(0.0, 0.0, np.deg2rad(o.yaw_deg)), [o.x, o.y, table_z + DROP_HEIGHT])
    plant.SetDefaultFloatingBaseBodyPose(object_body, X_WO)

    lcm_buses = ApplyLcmBusConfig(scenario.lcm_buses, builder) if scenario.lcm_buses else None
    _apply_driver_configs_sim(builder, plant, scenario, instances)
    X_WC = _apply_camera_configs(builder, plant, scene_graph, scenario, _camera_buses(builder, scenario, lcm_buses))
    sensor = builder.GetSubsystemByName(f"rgbd_sensor_{scenario.perception.camera}")
    add_perception(builder, scenario, X_WC, table_z, sensor.GetOutputPort("depth_image_32f"))

    # Export "cheat" ports: ground truth that only a simulation has (no hardware twin).
    builder.ExportOutput(plant.get_state_output_port(), ports.SIM_ONLY_PLANT_STATE)
    builder.ExportOutput(plant.get_body_poses_output_port(), ports.SIM_ONLY_BODY_POSES)
    builder.ExportOutput(scene_graph.get_query_output_port(), ports.SIM_ONLY_QUERY_OBJECT)

    if meshcat is not None:
        add_visualization(builder, scenario, plant, scene_graph, meshcat, lcm_buses)
    diagram = builder.Build()
    diagram.set_name("usn_drake_station")
    return Station(diagram=diagram, plant=plant, scenario=scenario, object_model=model, object_mesh=mesh,
                   X_WO=X_WO, X_WC=X_WC, meshcat=meshcat, table_z=table_z, scene_graph=scene_graph)


# Drake's contact arrows at its default scale (10 N a metre) run metres long at grasp forces and
# streak across the scene; at this scale the fingers' 100 N squeeze is a 10 cm arrow. Forces under the
# threshold (resting contacts, grazes) are not drawn.
CONTACT_NEWTONS_PER_METRE = 1000.0
CONTACT_NEWTON_METRES_PER_METRE = 100.0
CONTACT_FORCE_THRESHOLD = 0.5     # N


def add_visualization(builder: DiagramBuilder, scenario: Scenario, plant: MultibodyPlant, scene_graph, meshcat,
                      lcm_buses=None) -> None:
    """``scenario.visualization`` as Drake applies it, except the contact forces: drawn at a
    scale where a grasp's forces stay beside the hand (``CONTACT_NEWTONS_PER_METRE``)."""
    import copy

    from pydrake.multibody.meshcat import ContactVisualizer, ContactVisualizerParams

    config = scenario.visualization
    without_contacts = copy.copy(config)
    without_contacts.publish_contacts = False
    ApplyVisualizationConfig(without_contacts, builder, lcm_buses=lcm_buses, plant=plant, scene_graph=scene_graph,
                             meshcat=meshcat)
    if config.publish_contacts:
        params = ContactVisualizerParams(publish_period=max(config.publish_period, 1.0 / 32.0),
                                         newtons_per_meter=CONTACT_NEWTONS_PER_METRE,
                                         newton_meters_per_meter=CONTACT_NEWTON_METRES_PER_METRE,
                                         force_threshold=CONTACT_FORCE_THRESHOLD,
                                         moment_threshold=CONTACT_FORCE_THRESHOLD / 10.0)
        ContactVisualizer.AddToBuilder(builder, plant, meshcat, params)


def points_in_object_frame(station: Station, points_W: np.ndarray) -> np.ndarray:
    return transform_points(station.X_WO.inverse().GetAsMatrix4(), points_W)
