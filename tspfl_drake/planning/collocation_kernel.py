"""DirectCollocation's dynamics constraints evaluated on the batched kernel.

Drake's ``DirectCollocation`` evaluates its dynamics constraint of every knot interval on the
``MultibodyPlant`` in ``AutoDiffXd``: three forward-dynamics evaluations per interval with
2n + m + 1 derivatives each. On a chaotic swing-up that SNOPT needs hundreds of evaluations to
make feasible (PAPAP's polish: 619 evaluations of 39 intervals) this is most of the solve's
wall time. :func:`use_kernel_dynamics` replaces those constraints, on the same decision
variables and with the same bounds, by the same Hermite-Simpson defect computed in one
compiled call per interval from :class:`~tspfl_drake.dynamics.PlanarChainKernel`'s forward
dynamics
(:meth:`~tspfl_drake.dynamics.PlanarChainKernel.collocation_defects`):

    x_c = (x0 + x1)/2 + h/8 (f(x0, u0) − f(x1, u1)),   u_c = (u0 + u1)/2,
    defect = −3/(2h) (x0 − x1) − (f(x0, u0) + f(x1, u1))/4 − f(x_c, u_c),

with f(x, u) = [v; v̇(q, v, u)] and its derivatives by the chain rule from the Jacobians of f:
∂v̇/∂q and ∂v̇/∂v by fourth-order central differences (step
:data:`~tspfl_drake.dynamics.collocation.FD_STEP`), ∂v̇/∂u exactly
(v̇ is affine in u inside the effort limits, so a one-sided difference is exact up to
rounding).
``tests/test_collocation_kernel.py`` proves the values (to 1e-12) and gradients (to 1e-8)
equal to Drake's own constraint on every model the kernel reads, and a solve equal to
Drake's.

Everything else in the program (costs, bounds, the trajectories reconstructed from the
solution) stays Drake's.
"""

from __future__ import annotations

import numpy as np
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff

from tspfl_drake.dynamics import PlanarChainKernel
from tspfl_drake.dynamics.threads import wait_for_compile
from tspfl_drake.errors import NotPlanarChainError


class KernelDefect:
    """The dynamics constraint of one knot interval, evaluated by the kernel: called by SNOPT
    with the interval's variables [h, x0, x1, u0, u1] as AutoDiffXd (or as floats), returns the
    Hermite-Simpson defect (2n) with its gradient.

    Args:
      model: a finalized continuous ``MultibodyPlant`` the kernel can read (a planar chain).
    Raises:
      NotPlanarChainError: the kernel cannot represent ``model``.
    """

    def __init__(self, model):
        self.kernel = PlanarChainKernel.from_plant(model)
        n, m = model.num_positions(), model.num_actuators()
        if model.num_velocities() != n or self.kernel.n != n or self.kernel.num_actuators != m:
            raise NotPlanarChainError("the kernel's coordinates are not the plant's")
        #: The number of variables of one interval, 1 + 4n + 2m.
        self.size = 1 + 4 * n + 2 * m
        wait_for_compile()
        self._D, self._G = np.empty((1, 2 * n)), np.empty((1, 2 * n, self.size))

    def evaluate(self, z) -> tuple[np.ndarray, np.ndarray]:
        """(defect (2n,), gradient (2n, size)) at the float variables ``z`` (validated)."""
        D, G = self.kernel.collocation_defects(np.reshape(z, (1, -1)))
        return D[0], G[0]

    def __call__(self, z):
        if z.dtype != object:
            return self.evaluate(np.asarray(z, dtype=float))[0]
        # SNOPT's hot loop: the compiled rows on this interval, without the batch checks (SNOPT
        # keeps h within its positive bounds).
        value, dz = ExtractValue(z).reshape(1, -1), ExtractGradient(z)
        if not value[0, 0] > 0.0:
            raise ValueError(f"a knot interval's h must be positive, got {value[0, 0]!r}")
        self.kernel.collocation_defect_into(value, self._D, self._G)
        return InitializeAutoDiff(self._D[0], self._G[0] @ dz).ravel()


def use_kernel_dynamics(dc, model) -> int:
    """Replaces the dynamics constraints of Drake's ``DirectCollocation`` ``dc`` (on ``model``)
    by kernel-evaluated ones on the same variables (see the module docstring). Returns how
    many were replaced.

    Raises:
      NotPlanarChainError: the kernel cannot represent ``model`` (``dc`` is left unchanged).
    """
    defect = KernelDefect(model)
    prog = dc.prog()
    size = defect.size
    bindings = [
        b
        for b in prog.GetAllConstraints()
        if type(b.evaluator()).__name__.startswith("DirectCollocationConstraint")
    ]
    for b in bindings:
        if b.variables().size != size:
            raise NotPlanarChainError(
                f"a collocation constraint on {b.variables().size} variables, not {size}"
            )
    zero = np.zeros(2 * model.num_positions())
    for b in bindings:
        prog.RemoveConstraint(b)
        prog.AddConstraint(defect, zero, zero, b.variables(), "kernel collocation")
    return len(bindings)


__all__ = ["KernelDefect", "use_kernel_dynamics"]
