"""The sagittal template's kinematics, batched from the kernel's parameters: link angles,
points fixed in the links, the ground force at the pivot, and the body's outline.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from pydrake.geometry import Mesh, Role
from pydrake.multibody.plant import MultibodyPlant

from tspfl_drake.errors import ModelParameterError
from tspfl_drake.planning.kernel import PlanarChainKernel
from tspfl_drake.robots.littledog import make_littledog_plant
from tspfl_drake.robots.littledog_sagittal import (
    SAGITTAL_LINK_NAMES,
    add_littledog_sagittal,
    sagittal_parameters,
)

#: Chain index of the sagittal body link and of the front thigh / shank.
BODY = SAGITTAL_LINK_NAMES.index("body")
FRONT_THIGH = SAGITTAL_LINK_NAMES.index("front_thigh")
FRONT_SHANK = SAGITTAL_LINK_NAMES.index("front_shank")


def rot(theta: np.ndarray, p) -> np.ndarray:
    """R(θ) p for a batch of angles: (x, z) -> (x cos θ + z sin θ, -x sin θ + z cos θ)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c * p[0] + s * p[1], -s * p[0] + c * p[1]], axis=-1)


def link_angles(kernel: PlanarChainKernel, q: np.ndarray) -> np.ndarray:
    """Absolute link angles θ_i = Σ_{j<=i} (γ_j + s_j q_j), shape (B, n), in rad."""
    p = kernel.params
    return np.cumsum(p.angle_offset + p.axis_sign * np.asarray(q, dtype=float), axis=1)


def chain_points(kernel: PlanarChainKernel, q: np.ndarray, points) -> np.ndarray:
    """World (x, z) of points fixed in the chain's links, shape (B, len(points), 2), in m.

    Args:
      kernel: the chain's kernel (its geometry is the plant's).
      q: configurations (B, n).
      points: ``(link index, (x, z))`` pairs: a point at (x, z) from the link's joint, in the
        link's axes (for the sagittal LittleDog, the link frame sits at its joint).
    """
    p = kernel.params
    q = np.atleast_2d(q)
    theta = link_angles(kernel, q)
    joints = [np.broadcast_to(p.joint_origin, (len(q), 2))]
    for i in range(kernel.n):
        joints.append(joints[-1] + rot(theta[:, i], p.link_vector[i]))
    return np.stack([joints[i] + rot(theta[:, i], off) for i, off in points], axis=1)


def pivot_force(kernel: PlanarChainKernel, q, v, u) -> np.ndarray:
    """Ground force on the chain at its pivot, F = m (a_COM - g), shape (B, 2) [x, z], in N."""
    vdot = kernel.forward_dynamics(q, v, u)
    a = np.einsum("bij,bj->bi", kernel.com_jacobian(q), vdot) + kernel.com_bias(q, v)
    return float(kernel.params.mass.sum()) * (a - kernel.params.gravity)


@functools.lru_cache(maxsize=1)
def body_outline() -> np.ndarray:
    """Convex hull (x, z) of LittleDog's body mesh, in its body frame (N, 2), in m.

    LittleDog's ``body`` has no collision geometry, so the template and the 3-D metrics judge
    "the body touches the ground" on this outline of its visual mesh (see :func:`mesh_vertices`).
    """
    parts = make_littledog_plant(finalize=False)
    parts.plant.Finalize()
    V = mesh_vertices(parts.scene_graph, parts.plant, parts.plant.GetBodyByName("body"))
    pts = sorted({(round(float(x), 6), round(float(z), 6)) for x, z in V[:, [0, 2]]})

    def half(points):  # Andrew's monotone chain
        h = []
        for p in points:
            while (
                len(h) >= 2
                and (
                    (h[-1][0] - h[-2][0]) * (p[1] - h[-2][1])
                    - (h[-1][1] - h[-2][1]) * (p[0] - h[-2][0])
                )
                <= 0
            ):
                h.pop()
            h.append(p)
        return h[:-1]

    return np.array(half(pts) + half(pts[::-1]))


def body_low(kernel, q, p_BodyLo_Bo) -> np.ndarray:
    """Lowest point of the body outline above the ground (z = -foot_radius), m, per q."""
    radius = sagittal_parameters().foot_radius
    pts = [(BODY, tuple(p_BodyLo_Bo + v)) for v in body_outline()]
    return chain_points(kernel, q, pts)[:, :, 1].min(axis=1) + radius


def make_sagittal_plant(*, unlimited: bool = False) -> MultibodyPlant:
    """The continuous sagittal LittleDog; ``unlimited`` drops the effort limits (for checks of
    Theorem 2 with the torque the controller demands, which the plant would otherwise clamp)."""
    plant = MultibodyPlant(0.0)
    add_littledog_sagittal(plant)
    if unlimited:
        for a in plant.GetJointActuatorIndices():
            plant.get_joint_actuator(a).set_effort_limit(math.inf)
    plant.Finalize()
    return plant


def mesh_vertices(scene_graph, plant, body) -> np.ndarray:
    """Vertices (N, 3), in the body frame, of the convex hulls of a body's mesh visuals.

    LittleDog's ``body`` has no collision geometry (only the lower legs do), so "the body
    touches the ground" is judged on its visual mesh (``body.obj``, scaled as in the URDF); the
    hull has the mesh's lowest point.
    """
    inspector = scene_graph.model_inspector()
    frame_id = plant.GetBodyFrameIdOrThrow(body.index())
    pts = []
    for gid in inspector.GetGeometries(frame_id, Role.kIllustration):
        shape = inspector.GetShape(gid)
        if not isinstance(shape, Mesh):
            continue
        hull = shape.GetConvexHull()  # in the geometry frame, scale applied
        V = np.array([hull.vertex(i) for i in range(hull.num_vertices())])
        X_BG = inspector.GetPoseInFrame(gid)
        pts.append((X_BG.rotation().matrix() @ V.T).T + X_BG.translation())
    if not pts:
        raise ModelParameterError(f"body {body.name()!r} has no mesh visual")
    return np.vstack(pts)
