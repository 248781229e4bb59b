"""The sagittal template's kinematics, batched from the kernel's parameters: link angles,
points fixed in the links, the ground force at the pivot, and the body's outline.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import Capsule, Mesh, Role
from pydrake.multibody.plant import MultibodyPlant

from tspfl_drake.dynamics import PlanarChainKernel
from tspfl_drake.errors import ModelParameterError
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
    return _rot_cs(np.cos(theta), np.sin(theta), p)


def link_angles(kernel: PlanarChainKernel, q: np.ndarray) -> np.ndarray:
    """Absolute link angles θ_i = Σ_{j<=i} (γ_j + s_j q_j), shape (B, n), in rad."""
    p = kernel.params
    return np.cumsum(p.angle_offset + p.axis_sign * np.asarray(q, dtype=float), axis=1)


def pivot_point(kernel: PlanarChainKernel, q: np.ndarray) -> np.ndarray:
    """World (x, z) of the chain's first joint (the back feet's centre), shape (B, 2), in m: the
    pivot, moved along x by the rolling radius per radian from its reference angle when the
    kernel's first joint rolls."""
    p = kernel.params
    q = np.atleast_2d(q)
    o = np.repeat(np.asarray(p.joint_origin, dtype=float)[None], len(q), axis=0)
    if p.rolling_radius:
        o[:, 0] += p.rolling_radius * (q[:, 0] - p.rolling_reference)
    return o


@dataclass(frozen=True)
class ChainPose:
    """A batch of configurations' link angles ``theta`` (B, n), their cosines ``c`` and sines
    ``s``, and the joint points ``joints`` (B, n + 1, 2) in the world (the last one the chain's
    end): computed once and shared by the point functions below (``pose=``)."""

    theta: np.ndarray
    c: np.ndarray
    s: np.ndarray
    joints: np.ndarray


def chain_pose(kernel: PlanarChainKernel, q: np.ndarray) -> ChainPose:
    """The :class:`ChainPose` of configurations q (B, n)."""
    p = kernel.params
    q = np.atleast_2d(q)
    theta = link_angles(kernel, q)
    c, s = np.cos(theta), np.sin(theta)
    joints = np.empty((len(q), kernel.n + 1, 2))
    joints[:, 0] = pivot_point(kernel, q)
    for i in range(kernel.n):
        joints[:, i + 1] = joints[:, i] + _rot_cs(c[:, i], s[:, i], p.link_vector[i])
    return ChainPose(theta, c, s, joints)


def _pose_of(kernel: PlanarChainKernel, q, pose: ChainPose | None) -> ChainPose:
    """``pose`` if given (it must be of as many configurations as q), else q's."""
    if pose is None:
        return chain_pose(kernel, q)
    if len(pose.theta) != len(np.atleast_2d(q)):
        raise ValueError(
            f"a pose of {len(pose.theta)} configurations for {len(np.atleast_2d(q))} of q"
        )
    return pose


def _rot_cs(c, s, p) -> np.ndarray:
    """:func:`rot` with the angles' cosines and sines given."""
    return np.stack([c * p[0] + s * p[1], -s * p[0] + c * p[1]], axis=-1)


def chain_points(
    kernel: PlanarChainKernel, q: np.ndarray, points, pose: ChainPose | None = None
) -> np.ndarray:
    """World (x, z) of points fixed in the chain's links, shape (B, len(points), 2), in m.

    Args:
      kernel: the chain's kernel (its geometry is the plant's).
      q: configurations (B, n).
      points: ``(link index, (x, z))`` pairs: a point at (x, z) from the link's joint, in the
        link's axes (for the sagittal LittleDog, the link frame sits at its joint).
      pose: q's :func:`chain_pose`, if already computed.
    """
    pose = _pose_of(kernel, q, pose)
    return np.stack(
        [pose.joints[:, i] + _rot_cs(pose.c[:, i], pose.s[:, i], off) for i, off in points], axis=1
    )


def link_points(
    kernel: PlanarChainKernel, q: np.ndarray, link: int, offsets, pose: ChainPose | None = None
) -> np.ndarray:
    """World (x, z) of many points fixed in one link, shape (B, N, 2), in m: the same numbers
    as :func:`chain_points` with ``[(link, o) for o in offsets]``, with the link's pose computed
    once per configuration."""
    pose = _pose_of(kernel, q, pose)
    origin = pose.joints[:, link]
    P = np.asarray(offsets, dtype=float)
    c, s = pose.c[:, link][:, None], pose.s[:, link][:, None]
    x = c * P[:, 0] + s * P[:, 1]
    z = -s * P[:, 0] + c * P[:, 1]
    return origin[:, None, :] + np.stack([x, z], axis=-1)


def lowest_z(
    kernel: PlanarChainKernel, q: np.ndarray, link: int, polygon, pose: ChainPose | None = None
) -> np.ndarray:
    """Least world z (m) of a convex polygon fixed in one link, per configuration (B,): the
    same numbers as ``link_points(kernel, q, link, polygon)[:, :, 1].min(axis=1)``.

    ``polygon`` (N, 2) lists the vertices counter-clockwise in the link's (x, z) axes. A vertex
    p sits at height z_0 + p · w(θ), w = (-sin θ, cos θ), so the lowest one is where the
    polygon's support in the direction -w touches: vertex j + 1 while the angle of -w lies
    between the outward normals of edges j and j + 1. That vertex is looked up from the link's
    angle and evaluated alone, instead of all N.
    """
    pose = _pose_of(kernel, q, pose)
    P = np.ascontiguousarray(polygon, dtype=float)
    breaks, vertex = _support_table(P.tobytes(), len(P))
    theta = pose.theta[:, link]
    z0 = pose.joints[:, link, 1]
    a = np.mod(theta - 0.5 * np.pi, 2.0 * np.pi)  # the angle of -w = (sin θ, -cos θ)
    k = vertex[(np.searchsorted(breaks, a, side="right") - 1) % len(breaks)]
    return z0 + (-pose.s[:, link] * P[k, 0] + pose.c[:, link] * P[k, 1])


@functools.lru_cache(maxsize=8)
def _support_table(data: bytes, n: int) -> tuple[np.ndarray, np.ndarray]:
    """For a counter-clockwise convex polygon: its edges' outward-normal angles in [0, 2π),
    sorted, and per angle the vertex that maximizes p · d for directions d from that angle to
    the next (the edge's end vertex)."""
    P = np.frombuffer(data).reshape(n, 2)
    e = np.roll(P, -1, axis=0) - P
    e_next = np.roll(e, -1, axis=0)
    left = e[:, 0] * e_next[:, 1] - e[:, 1] * e_next[:, 0] >= 0.0  # every corner turns left
    beta = np.mod(np.arctan2(-e[:, 0], e[:, 1]), 2.0 * np.pi)  # normal (e_z, -e_x)
    # ... and the normals go round once: their angles fall back only once, cyclically.
    once = np.count_nonzero(np.roll(beta, -1) < beta) == 1
    if n < 3 or not (left.all() and once):
        raise ModelParameterError(
            "lowest_z needs a convex polygon with its vertices counter-clockwise in (x, z)"
        )
    order = np.argsort(beta, kind="stable")
    return beta[order], (order + 1) % n


def pivot_force(kernel: PlanarChainKernel, q, v, u) -> np.ndarray:
    """Ground force on the chain at its pivot, F = m (a_COM - g), shape (B, 2) [x, z], in N."""
    vdot = kernel.forward_dynamics(q, v, u)
    _, Jc, bias = kernel.com_terms(q, v)
    a = np.einsum("bij,bj->bi", Jc, vdot) + bias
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


@functools.lru_cache(maxsize=1)
def shank_capsule() -> tuple[tuple[float, float], tuple[float, float], float]:
    """The front lower leg's collision capsule in the front shank's frame: the (x, z) ends of
    its axis and its radius, m (read from the 3-D robot's URDF; the left and right legs' are
    alike, the sagittal shank frame is LittleDog's lower-leg frame at the knee)."""
    parts = make_littledog_plant(finalize=False)
    plant, inspector = parts.plant, parts.scene_graph.model_inspector()
    body = plant.GetBodyByName("front_left_lower_leg")
    for gid in plant.GetCollisionGeometriesForBody(body):
        shape = inspector.GetShape(gid)
        if isinstance(shape, Capsule):
            X = inspector.GetPoseInFrame(gid)
            half = X.rotation().matrix()[:, 2] * shape.length() / 2
            a, b = X.translation() - half, X.translation() + half
            return (float(a[0]), float(a[2])), (float(b[0]), float(b[2])), shape.radius()
    raise ModelParameterError("LittleDog's front lower leg has no collision capsule")


#: How far (m) the coarse body outline may lie inside the exact one (:func:`coarse_body_outline`).
COARSE_OUTLINE_TOLERANCE = 1e-3


@functools.lru_cache(maxsize=1)
def coarse_body_outline() -> tuple[np.ndarray, float]:
    """A subset of :func:`body_outline`'s vertices, (M, 2), and how far (m) the exact outline
    reaches beyond it: vertices are dropped while every dropped vertex stays within
    :data:`COARSE_OUTLINE_TOLERANCE` of the polygon kept. The kept polygon lies inside the
    exact (convex) one, so a clearance computed on it, less that distance, is a lower bound of
    the exact clearance; it has several times fewer vertices to test."""
    full = body_outline()
    keep = list(range(len(full)))

    def error(keep_idx):
        """The largest distance of an exact vertex to the polygon of ``keep_idx``'s edges."""
        a = full[keep_idx]
        e = np.roll(a, -1, axis=0) - a
        w = full[:, None, :] - a[None]
        t = np.clip(np.sum(w * e, axis=2) / np.sum(e * e, axis=1), 0.0, 1.0)
        return float(np.linalg.norm(w - t[..., None] * e, axis=2).min(axis=1).max())

    changed = True
    while changed:
        changed = False
        for i in range(len(keep)):
            trial = keep[:i] + keep[i + 1 :]
            if len(trial) >= 3 and error(trial) <= COARSE_OUTLINE_TOLERANCE:
                keep = trial
                changed = True
                break
    return full[keep], error(keep)


def body_low(kernel, q, p_BodyLo_Bo, pose: ChainPose | None = None) -> np.ndarray:
    """Lowest point of the body outline above the ground (z = -foot_radius), m, per q."""
    radius = sagittal_parameters().foot_radius
    return lowest_z(kernel, q, BODY, np.asarray(p_BodyLo_Bo) + body_outline(), pose) + radius


def body_outline_points(kernel, q, p_BodyLo_Bo) -> np.ndarray:
    """The body outline's vertices (:func:`body_outline`) in the world, (B, N, 2), m."""
    return link_points(kernel, q, BODY, np.asarray(p_BodyLo_Bo) + body_outline())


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
