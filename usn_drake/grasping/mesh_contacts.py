"""Contacts moved onto a mesh's own faces, where the true shape is known (``quality --mesh``).

The closure finds contacts on a signed-distance grid, whose normals come from
the interpolated gradient: good on flat faces, but averaged across edges and
corners, where a finger often rests. When the shape is a mesh (the ground
truth, or a user's model), each contact is moved to the nearest point on the
mesh surface and takes the normal of the face it lands on, so epsilon and
volume are computed from the true surface.
"""

from __future__ import annotations

from dataclasses import replace

import trimesh

from usn_drake.grasping.closure import ClosureResult


def contacts_on_mesh(closure: ClosureResult, mesh: trimesh.Trimesh, shape: int = 0) -> ClosureResult:
    """``closure`` with the touching contacts of shape ``shape`` (the mesh's) snapped onto ``mesh``:
    nearest surface point and that face's outward normal. Other shapes and slots are unchanged."""
    points = closure.contact_points.copy()
    normals = closure.contact_normals.copy()
    touching = closure.in_contact[:, shape]
    if touching.any():
        closest, _, face = trimesh.proximity.closest_point(mesh, closure.contact_points[:, shape][touching])
        points[:, shape][touching] = closest
        normals[:, shape][touching] = mesh.face_normals[face]
    return replace(closure, contact_points=points, contact_normals=normals)
