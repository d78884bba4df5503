"""The robot-only plant that IK plans on, built from the same scenario as the station.

It holds what the scenario's directives weld (the Panda, the Barrett hand, the
table) and, optionally, the estimated object as a fixed convex obstacle: the
planner only knows the object through its completion, never its true mesh.
The simulated station's object model is deliberately absent.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import trimesh
from pydrake.geometry import (
    CollisionFilterDeclaration,
    Convex,
    GeometryInstance,
    GeometrySet,
    MakePhongIllustrationProperties,
    ProximityProperties,
    SceneGraph,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.framework import Context, Diagram, DiagramBuilder

from usn_drake.scene.models import add_directive_models, table_top_z
from usn_drake.scene.schema import Scenario

PALM_FRAME = "bh_palm"


@dataclass
class RobotPlant:
    """A diagram (plant + scene graph) for IK and collision queries, with its handles.

    The estimated object is not in the diagram's model: each new context gets it
    (``obstacle_vertices``, its convex hull), so one robot diagram serves every plan."""

    diagram: Diagram
    plant: MultibodyPlant
    scene_graph: SceneGraph
    arm: object                      # ModelInstanceIndex of the Panda
    hand: object                     # ModelInstanceIndex of the Barrett hand
    palm_frame: object               # the hand's bh_palm frame
    hand_geometries: GeometrySet
    table_z: float
    world_geometries: GeometrySet = dataclasses.field(default_factory=GeometrySet)   # on bodies welded to the world
    obstacle_vertices: np.ndarray | None = None    # (3, V) world frame; None: no obstacle

    def new_context(self, hand_may_touch_object: bool = False) -> Context:
        """A fresh diagram context holding the obstacle; with ``hand_may_touch_object`` the
        hand-object pairs are filtered out of collision queries (at and near the grasp the hand
        is meant to touch it)."""
        context = self.diagram.CreateDefaultContext()
        if self.obstacle_vertices is None:
            return context
        sg_context = self.scene_graph.GetMyMutableContextFromRoot(context)
        geometry = GeometryInstance(RigidTransform(), Convex(self.obstacle_vertices, "estimated_object"),
                                    "estimated_object")
        geometry.set_proximity_properties(ProximityProperties())
        geometry.set_illustration_properties(MakePhongIllustrationProperties([0.9, 0.5, 0.1, 0.4]))
        obstacle = self.scene_graph.RegisterGeometry(sg_context, self.plant.get_source_id(),
                                                     self.scene_graph.world_frame_id(), geometry)
        # Fixed in the world like the table: never a pair with it (as the plant filters the
        # geometry of everything welded to the world when it finalises).
        self.scene_graph.collision_filter_manager(sg_context).Apply(
            CollisionFilterDeclaration().ExcludeBetween(self.world_geometries, GeometrySet([obstacle])))
        if hand_may_touch_object:
            self.scene_graph.collision_filter_manager(sg_context).Apply(
                CollisionFilterDeclaration().ExcludeBetween(self.hand_geometries, GeometrySet([obstacle])))
        return context

    def with_obstacle(self, obstacle_W: trimesh.Trimesh | None) -> "RobotPlant":
        """The same robot diagram with ``obstacle_W`` (world-frame mesh, used as its convex hull)
        as the obstacle of its new contexts."""
        vertices = None
        if obstacle_W is not None:
            vertices = np.asarray(trimesh.convex.convex_hull(obstacle_W).vertices, float).T.copy()
        return dataclasses.replace(self, obstacle_vertices=vertices)

    def arm_positions(self, context: Context) -> np.ndarray:
        return self.plant.GetPositions(self.plant.GetMyContextFromRoot(context), self.arm)

    def min_distance(self, context: Context, q_arm: np.ndarray, q_hand: np.ndarray) -> float:
        """Smallest signed distance between any unfiltered pair of collision geometries."""
        plant_context = self.plant.GetMyMutableContextFromRoot(context)
        self.plant.SetPositions(plant_context, self.arm, q_arm)
        self.plant.SetPositions(plant_context, self.hand, q_hand)
        query = self.plant.get_geometry_query_input_port().Eval(plant_context)
        pairs = query.ComputeSignedDistancePairwiseClosestPoints(max_distance=0.5)
        return min((p.distance for p in pairs), default=np.inf)


def make_robot_plant(scenario: Scenario, arm_name: str = "panda", obstacle_W: trimesh.Trimesh | None = None
                     ) -> RobotPlant:
    """The directives' models (robot, hand, table) welded as the station welds them, plus
    ``obstacle_W`` (world-frame mesh, used as its convex hull) fixed in the world."""
    return RobotPlantFactory(scenario, arm_name)(obstacle_W)


class RobotPlantFactory:
    """``factory(obstacle_W)`` -> the robot plant with that obstacle; the robot diagram itself is
    built once, here.

    Building it (parsing the models, finalising) takes about 0.2 s, so it is done once, not
    for each plan (on hardware: once in the planning worker, ``systems.background``)."""

    def __init__(self, scenario: Scenario, arm_name: str = "panda"):
        self._made_from = (scenario, arm_name)
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)   # kinematics only
        add_directive_models(plant, scenario)
        arm = plant.GetModelInstanceByName(arm_name)
        hand = plant.GetModelInstanceByName(scenario.model_drivers[arm_name].hand_model_name)
        plant.Finalize()
        diagram = builder.Build()
        hand_ids = [g for b in plant.GetBodyIndices(hand)
                    for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))]
        world_ids = [g for body in plant.GetBodiesWeldedTo(plant.world_body())
                     for g in plant.GetCollisionGeometriesForBody(body)]
        self.robot = RobotPlant(diagram, plant, scene_graph, arm, hand, plant.GetFrameByName(PALM_FRAME, hand),
                                GeometrySet(hand_ids), table_top_z(plant, scenario), GeometrySet(world_ids))

    def __reduce__(self):
        """Pickled as the scenario it is built from (the planning worker builds its own)."""
        return RobotPlantFactory, self._made_from

    def __call__(self, obstacle_W: trimesh.Trimesh | None = None) -> RobotPlant:
        return self.robot.with_obstacle(obstacle_W)
