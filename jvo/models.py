"""Linear agent models ``x_{t+1} = A x_t + B u_t + w_t`` with position and velocity extractors."""

from __future__ import annotations

import dataclasses

import numpy as np

from ._errors import ParamsError

__all__ = ["LinearModel", "double_integrator"]


@dataclasses.dataclass(frozen=True, eq=False)
class LinearModel:
    """A discrete-time linear model with position/velocity extractors (SPEC §1).

    Attributes:
        A: (nx, nx) float64 state matrix.
        B: (nx, nu) float64 input matrix.
        Lp: (2, nx) float64 extracts the planar position ``p = Lp x`` [m].
        Lv: (2, nx) float64 extracts the planar velocity ``v = Lv x`` [m/s].
    """

    A: np.ndarray
    B: np.ndarray
    Lp: np.ndarray
    Lv: np.ndarray

    def __post_init__(self):
        A, B, Lp, Lv = (np.array(m, dtype=np.float64) for m in (self.A, self.B, self.Lp, self.Lv))
        nx = A.shape[0]
        if A.shape != (nx, nx) or B.ndim != 2 or B.shape[0] != nx:
            raise ParamsError(f"A must be (nx, nx) and B (nx, nu); got A {A.shape}, B {B.shape}.")
        for name, L in (("Lp", Lp), ("Lv", Lv)):
            if L.shape != (2, nx):
                raise ParamsError(f"{name} must have shape (2, {nx}), got {L.shape}.")
        for name, m in (("A", A), ("B", B), ("Lp", Lp), ("Lv", Lv)):
            if not np.all(np.isfinite(m)):
                raise ParamsError(f"model matrix {name} contains NaN or inf.")
            m.setflags(write=False)
            object.__setattr__(self, name, m)

    @property
    def nx(self) -> int:
        """The state dimension (4 for the double integrator)."""
        return self.A.shape[0]

    @property
    def nu(self) -> int:
        """The input dimension (2 for the double integrator)."""
        return self.B.shape[1]


def double_integrator(tau: float) -> LinearModel:
    """The planar double integrator of SPEC §1, state ``[px, py, vx, vy]``, input ``[ax, ay]``.

    Args:
        tau: sampling time [s], > 0.
    """
    if not tau > 0:
        raise ParamsError(f"tau must be > 0 s, got {tau}.")
    t = float(tau)
    A = np.array([[1, 0, t, 0], [0, 1, 0, t], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=np.float64)
    B = np.array([[t * t / 2, 0], [0, t * t / 2], [t, 0], [0, t]], dtype=np.float64)
    Lp = np.array([[1, 0, 0, 0], [0, 1, 0, 0]], dtype=np.float64)
    Lv = np.array([[0, 0, 1, 0], [0, 0, 0, 1]], dtype=np.float64)
    return LinearModel(A, B, Lp, Lv)
