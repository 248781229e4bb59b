"""Dynamics: the compiled (numba) kernel for planar serial chains, read from a plant, below the
planner and the controller. Imports only ``robots`` below it.

The planner expands every search node by every discrete task action and rolls each child
forward: one short rollout per node and action in every expansion. A MultibodyPlant context
evaluates the dynamics one state per call, each call paid from Python; this package does the
same mathematics for the one kind of robot the planner rolls out -- a planar serial chain of
revolute joints about +y in the x-z plane (the pendula of :mod:`tspfl_drake.robots.pendulum`,
1..20 links, and the sagittal LittleDog, whose first joint may roll; prismatic joints run
:mod:`~tspfl_drake.dynamics.general`)
-- in compiled, batched loops (docs/results.md has its speed against the plant's). The same
terms give :class:`~tspfl_drake.control.pfl.TaskSpacePFL` its fast path for one state
(:mod:`~tspfl_drake.dynamics.law`). Nothing is retyped: :meth:`PlanarChainKernel.from_plant` reads
every number (masses, COMs, inertias, joint frame poses, axes, gravity, actuation matrix,
reflected rotor inertia, joint damping, position and effort limits) from a finalized plant and
refuses any plant that is not such a chain (:class:`NotPlanarChainError`). The tests check each
quantity against the plant's own to 1e-9.

Planar kinematics (all vectors are (x, z) pairs in the world). A rotation by φ about +y maps
(a, b) to R(φ)(a, b) = (a cos φ + b sin φ, -a sin φ + b cos φ). Body i has absolute angle
θ_i = Σ_{j<=i} (γ_j + s_j q_j), where s_j = ±1 is the sign of joint j's axis along y and γ_j
the fixed y-rotation of its parent frame F less that of its child frame M. With ``J_i`` the
point on joint i's axis, ``ℓ_i`` the vector from joint i to joint i+1 and ``d_i`` from joint
i to the COM of body i (both fixed in body i, read from the joint frames' poses):

    J_1 = p_WF1,   J_{i+1} = J_i + R(θ_i) ℓ_i,   c_i = J_i + R(θ_i) d_i.

A joint rate s_j v_j moves every point p outboard of joint j with velocity
s_j v_j (r_z, -r_x), r = p - J_j. The composite first moment and inertia of bodies i >= k,

    h_k = Σ_{i>=k} m_i (c_i - J_k),   Ic_k = Σ_{i>=k} [I_i + m_i |c_i - J_k|²]

(I_i the rotational inertia about the COM, about y), give the composite-rigid-body mass
matrix M_jk = s_j s_k [Ic_k + (J_k - J_j) · h_k] for j <= k (plus the actuators' reflected
inertia on the diagonal), the COM p = J_1 + h_1 / m_tot and its Jacobian column
J_c[:, k] = (s_k / m_tot) (h_k,z, -h_k,x). The velocity-product (v̇ = 0) accelerations follow
from θ̈ = 0: J̈_{i+1} = J̈_i - ω_i² R(θ_i) ℓ_i, c̈_i = J̈_i - ω_i² R(θ_i) d_i with ω_i = Σ s_j v_j;
one backward Newton-Euler sweep of the forces m_i (c̈_i - g) then gives h = C(q,v) v - τ_g
(+ the joint damping D v), where moments are y components (r × f)_y = r_z f_x - r_x f_z.
Forward dynamics (M v̇ = B u - h) runs the articulated-body algorithm in the same planar terms
(see :func:`~tspfl_drake.dynamics.blocks._vdot`) rather than factoring M: O(n) instead
of the O(n³) of forming M and its Cholesky factor, so the saving grows with the chain's length.
Drake's equation is M v̇ + C v = τ_g + B u; like
the plant, the kernel clamps u to ±effort limit before applying it and ignores joint limits
in the dynamics (a continuous plant does not enforce them; :meth:`PlanarChainKernel.integrate`
flags them).

TS-PFL with the COM task (Shkolnik & Tedrake 2008, Theorem 1). The task is y = [θ, r] with
(x, z) the COM, r = |(x, z)| and θ = atan2(-x, -z) - π (upright = 0; the wrapping does not
matter for J and J̇v). With G = ∂y/∂p = [[z, -x] / r², [x, z] / r] the chain rule gives
J = G J_c and J̇v = G J̇_c v + [-2 (z ẋ - x ż)(x ẋ + z ż) / r⁴, (z ẋ - x ż)² / r³]. The
coordinates split into passive (1) and actuated (2) ones by the rows of the actuation matrix;
with h = C v - τ_g + D v:

    J̄ = J2 - J1 M11⁻¹ M12,    q̈2 = J̄⁺ [V - J̇v + J1 M11⁻¹ h1],    q̈1 = -M11⁻¹ (M12 q̈2 + h1),
    τ2 = M21 q̈1 + M22 q̈2 + h2,    u = B2⁺ τ2  (B2 = actuated rows of the actuation matrix),

where J̄⁺ = J̄ᵀ (J̄ J̄ᵀ + λ² I)⁻¹ is damped near rank loss: σ_min is the p-th (= 2nd) singular
value of J̄ (0 if fewer than 2 joints are actuated) and λ² = 0 if σ_min >= σ_th, else
σ_th² (1 - (σ_min / σ_th)²). The 2 x l matrix J̄ is factored as J̄ = L Qᵀ (Gram-Schmidt on its
rows, larger row first, L lower triangular), which gives σ_min to absolute precision
ε σ_max (the normal matrix J̄ J̄ᵀ would give only √ε) and J̄⁺ = Q Lᵀ (L Lᵀ + λ² I)⁻¹ in a closed
form without cancellation. τ is affine in V, so each node's map u = A V + b is built once and
applied to every action. Where r is below ``COM_RADIUS_EPS`` times the chain's reach the task
is singular: J and J̇v are taken as zero, so σ_min = 0 and the torques stay finite.

Every batch element is independent and a batch is split into chunks run on several threads
(:mod:`~tspfl_drake.dynamics.threads`), so results do not depend on the number of threads or
their scheduling. The compiled functions are cached on disk by numba: the first run on a
machine compiles them, later runs load them (:mod:`~tspfl_drake.dynamics.warmup` compiles them
ahead, in another process, and reports how long it took), until any of the kernel's modules
changes (:mod:`~tspfl_drake.dynamics.cache`: one stamp for all of them).
"""

import importlib

from tspfl_drake.dynamics.warmup import (
    COMPILE_MESSAGE,
    SWINGUP_KERNELS,
    CompileJob,
    CompileReport,
    compile_kernels,
    compile_status,
    start_compiling,
)
from tspfl_drake.errors import NotPlanarChainError

# The kernel reads plants, so it imports pydrake; the warm-up must not (a program starts it
# before loading Drake), so the kernel's names are imported on first access (PEP 562).
_LAZY = {
    "COM_RADIUS_EPS": "tspfl_drake.dynamics.blocks",
    "ChainParameters": "tspfl_drake.dynamics.kernel",
    "PlanarChainKernel": "tspfl_drake.dynamics.kernel",
    "PLANAR_TOL": "tspfl_drake.robots.chain",
}


def __getattr__(name: str):
    if name not in _LAZY:
        raise AttributeError(f"module 'tspfl_drake.dynamics' has no attribute {name!r}")
    value = getattr(importlib.import_module(_LAZY[name]), name)
    globals()[name] = value
    return value


__all__ = [
    "COMPILE_MESSAGE",
    "COM_RADIUS_EPS",
    "PLANAR_TOL",
    "SWINGUP_KERNELS",
    "ChainParameters",
    "CompileJob",
    "CompileReport",
    "NotPlanarChainError",
    "PlanarChainKernel",
    "compile_kernels",
    "compile_status",
    "start_compiling",
]
