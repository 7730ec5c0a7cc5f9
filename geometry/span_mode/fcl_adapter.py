"""The only module that imports python-fcl.

It hides FCL's count-prefixed face arrays, its mutable request/result objects and
its transforms. Everything in and out is float64 numpy.
"""

from __future__ import annotations

import fcl
import numpy as np


def convex(vertices: np.ndarray, faces: tuple[tuple[int, ...], ...]) -> fcl.Convex:
    """An `fcl.Convex` from polygon faces, counter-clockwise seen from outside.

    vertices : (V, 3) float, metres
    faces : planar polygons as vertex-index tuples
    """
    flat: list[int] = []
    for face in faces:
        flat.append(len(face))
        flat.extend(int(i) for i in face)
    return fcl.Convex(
        np.ascontiguousarray(vertices, dtype=np.float64), len(faces), np.array(flat, dtype=np.int32)
    )


def mesh(vertices: np.ndarray, triangles: np.ndarray) -> fcl.BVHModel:
    """An OBB-RSS BVH triangle mesh (a surface: it does not see containment)."""
    model = fcl.BVHModel()
    model.beginModel(int(vertices.shape[0]), int(triangles.shape[0]))
    model.addSubModel(
        np.ascontiguousarray(vertices, dtype=np.float64),
        np.ascontiguousarray(triangles, dtype=np.int32),
    )
    model.endModel()
    return model


def collision_object(geometry, transform: np.ndarray | None = None) -> fcl.CollisionObject:
    """Wrap a geometry with an optional (4, 4) rigid transform."""
    if transform is None:
        return fcl.CollisionObject(geometry)
    tf = fcl.Transform(np.asarray(transform[:3, :3], dtype=np.float64), transform[:3, 3])
    return fcl.CollisionObject(geometry, tf)


def set_transform(obj: fcl.CollisionObject, transform: np.ndarray) -> None:
    obj.setTransform(fcl.Transform(np.asarray(transform[:3, :3], np.float64), transform[:3, 3]))


def distance(
    obj1: fcl.CollisionObject, obj2: fcl.CollisionObject, signed: bool = True
) -> tuple[float, np.ndarray, np.ndarray]:
    """GJK/BVH distance and nearest points (world frame of the objects).

    Approximate: the value can be off by about 1e-6 m. Returns a distance <= 0 when
    FCL finds the objects in contact (nearest points are then unreliable). With
    ``signed=False`` contact is reported without a penetration depth, which is
    much cheaper for meshes (no EPA).
    """
    request = fcl.DistanceRequest(enable_nearest_points=True, enable_signed_distance=signed)
    result = fcl.DistanceResult()
    d = fcl.distance(obj1, obj2, request, result)
    return float(d), np.array(result.nearest_points[0]), np.array(result.nearest_points[1])


def collide(obj1: fcl.CollisionObject, obj2: fcl.CollisionObject) -> bool:
    """Surface intersection test (misses containment of one mesh inside another)."""
    request = fcl.CollisionRequest()
    result = fcl.CollisionResult()
    return fcl.collide(obj1, obj2, request, result) > 0


def capsule_between(p0: np.ndarray, p1: np.ndarray, radius: float) -> fcl.CollisionObject:
    """A capsule of `radius` around the segment p0–p1 (FCL's capsule runs along local z).

    A zero radius is replaced by 1e-12 m (FCL needs a positive radius).
    """
    axis = np.asarray(p1, dtype=np.float64) - np.asarray(p0, dtype=np.float64)
    length = float(np.linalg.norm(axis))
    z = axis / length if length > 0 else np.array([0.0, 0.0, 1.0])
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    tf = np.eye(4)
    tf[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    tf[:3, 3] = 0.5 * (np.asarray(p0, dtype=np.float64) + np.asarray(p1, dtype=np.float64))
    return collision_object(fcl.Capsule(max(float(radius), 1e-12), length), tf)
