"""What the cameras see of the robot: its visual meshes, or lighter copies of them.

The cameras render the robot every frame in software (no GPU here), and its
visual meshes are most of a frame's triangles. :func:`UseCameraMeshes` gives the
cameras (the perception role) a copy of each of the robot's visual meshes with
fewer triangles, and leaves Meshcat (the illustration role) the full ones: the
same links, poses, colours and render labels, so that the label image and the
self-filter are unchanged but for the silhouette's detail.
"""

from __future__ import annotations

from pathlib import Path

from pydrake.geometry import GeometryInstance, Mesh, PerceptionProperties, Role
from pydrake.multibody.plant import MultibodyPlant

from lfd_drake.sim.panda import ensure_panda_model

__all__ = ["UseCameraMeshes"]


def UseCameraMeshes(
    plant: MultibodyPlant,
    scene_graph,
    instance,
    visual_faces: int,
    camera_faces: int | None,
) -> int:
    """Swaps the perception role of ``instance``'s visual meshes from the
    converted Panda at ``visual_faces`` triangles a mesh to the one at
    ``camera_faces`` (``None``, or the same count: nothing changes). Call it
    after ``plant.Finalize()`` and before the diagram's context is made. Meshes
    from elsewhere (e.g. a tool welded to the hand) keep theirs. Returns the
    number of meshes swapped."""
    if camera_faces is None or int(camera_faces) == int(visual_faces):
        return 0
    full = ensure_panda_model(max_faces=visual_faces).resolve()
    light = ensure_panda_model(max_faces=camera_faces).resolve()
    inspector = scene_graph.model_inspector()
    source = plant.get_source_id()
    swapped = 0
    for body_index in plant.GetBodyIndices(instance):
        body = plant.get_body(body_index)
        for gid in plant.GetVisualGeometriesForBody(body):
            props = inspector.GetPerceptionProperties(gid)
            shape = inspector.GetShape(gid)
            if props is None or not isinstance(shape, Mesh):
                continue
            path = Path(shape.source().path()).resolve()
            if not path.is_relative_to(full):
                continue
            mesh = Mesh(str(light / path.relative_to(full)), shape.scale3())
            geometry = GeometryInstance(
                inspector.GetPoseInFrame(gid), mesh, f"{inspector.GetName(gid)}_camera"
            )
            geometry.set_perception_properties(PerceptionProperties(props))
            scene_graph.RegisterGeometry(source, inspector.GetFrameId(gid), geometry)
            scene_graph.RemoveRole(source, gid, Role.kPerception)
            swapped += 1
    return swapped
