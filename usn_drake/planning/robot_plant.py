"""The robot-only plant that IK plans on, built from the same scenario as the station.

It holds what the scenario's directives weld (the Panda, the Barrett hand, the
table) and, optionally, the estimated object as a fixed convex obstacle: the
planner only knows the object through its completion, never its true mesh.
The simulated station's object model is deliberately absent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from pydrake.geometry import (CollisionFilterDeclaration, Convex, GeometryInstance, GeometrySet,
                              MakePhongIllustrationProperties, ProximityProperties, SceneGraph)
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import ModelDirectives, ProcessModelDirectives
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.framework import Context, Diagram, DiagramBuilder

from usn_drake.station.scenario import Scenario, ScenarioError

PALM_FRAME = "bh_palm"


@dataclass
class RobotPlant:
    """A diagram (plant + scene graph) for IK and collision queries, with its handles."""

    diagram: Diagram
    plant: MultibodyPlant
    scene_graph: SceneGraph
    arm: object                      # ModelInstanceIndex of the Panda
    hand: object                     # ModelInstanceIndex of the Barrett hand
    palm_frame: object               # the hand's bh_palm frame
    hand_geometries: GeometrySet
    object_geometries: GeometrySet   # empty without an obstacle
    table_z: float

    def new_context(self, hand_may_touch_object: bool = False) -> Context:
        """A fresh diagram context; with ``hand_may_touch_object`` the hand-object pairs are
        filtered out of collision queries (at and near the grasp the hand is meant to touch it)."""
        context = self.diagram.CreateDefaultContext()
        if hand_may_touch_object:
            sg_context = self.scene_graph.GetMyMutableContextFromRoot(context)
            self.scene_graph.collision_filter_manager(sg_context).Apply(
                CollisionFilterDeclaration().ExcludeBetween(self.hand_geometries, self.object_geometries))
        return context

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
    from usn_drake.station.builder import make_parser, table_top_z

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    try:
        ProcessModelDirectives(ModelDirectives(directives=scenario.directives), make_parser(plant))
    except Exception as exc:
        raise ScenarioError(f"directives: {exc}") from None
    arm = plant.GetModelInstanceByName(arm_name)
    hand_name = scenario.model_drivers[arm_name].hand_model_name
    hand = plant.GetModelInstanceByName(hand_name)
    object_ids = []
    if obstacle_W is not None:
        source = plant.get_source_id()
        hull = trimesh.convex.convex_hull(obstacle_W)
        shape = Convex(np.asarray(hull.vertices, float).T.copy(), "estimated_object")
        geometry = GeometryInstance(RigidTransform(), shape, "estimated_object")
        geometry.set_proximity_properties(ProximityProperties())
        geometry.set_illustration_properties(MakePhongIllustrationProperties([0.9, 0.5, 0.1, 0.4]))
        object_ids.append(scene_graph.RegisterAnchoredGeometry(source, geometry))
    plant.Finalize()
    diagram = builder.Build()
    hand_ids = [g for b in plant.GetBodyIndices(hand) for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))]
    return RobotPlant(diagram, plant, scene_graph, arm, hand, plant.GetFrameByName(PALM_FRAME, hand),
                      GeometrySet(hand_ids), GeometrySet(object_ids), table_top_z(plant, scenario))
