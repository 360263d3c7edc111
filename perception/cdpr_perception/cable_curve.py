"""The cable near its drawing point: the parabola in its vertical plane, :class:`CableCurve`.

``P(x) = A + x h(gamma) + (a x + c x^2) z`` (x horizontal span from the drawing point A, the
paper's parabola eq. 2 with ``a = tan(alpha)``, ``c = r / (2 B_x)``); the tangent at A is
``t_A = normalize(h + a z)`` and the cable force at A points along ``u_A = -t_A``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cdpr_core.types import FloatArray

Z_UP = np.array([0.0, 0.0, 1.0])


@dataclass
class CableCurve:
    """A sagging cable near its drawing point: ``P(x) = A + x h(gamma) + (a x + c x^2) z``.

    Attributes
    ----------
    A_base : (3,) drawing point, base frame, m.
    gamma : azimuth of the cable plane (rad), ``h = (cos, sin, 0)`` points from A toward B.
    a : slope ``dz/dx`` at A (= tan alpha).
    c : curvature coefficient (1/m), ``r / (2 B_x)`` for the parabola.
    """

    A_base: FloatArray
    gamma: float
    a: float
    c: float

    def points(self, x: FloatArray) -> FloatArray:
        """Points (n, 3), base frame, at horizontal spans x (n,) m."""
        x = np.asarray(x, float)
        h = np.array([np.cos(self.gamma), np.sin(self.gamma), 0.0])
        return self.A_base + np.outer(x, h) + np.outer(self.a * x + self.c * x**2, Z_UP)

    def tangent_A(self) -> FloatArray:
        """Unit tangent (3,) at A pointing toward B."""
        t = np.array([np.cos(self.gamma), np.sin(self.gamma), self.a])
        return t / np.linalg.norm(t)

    def u_A(self) -> FloatArray:
        """Unit direction of the cable force at A: ``-tangent_A``."""
        return -self.tangent_A()


def u_A_from_params(gamma: float, a: float) -> FloatArray:
    """``u_A`` (3,) of the curve parameters."""
    t = np.array([np.cos(gamma), np.sin(gamma), a])
    return -t / np.linalg.norm(t)


def u_A_jacobian(gamma: float, a: float) -> FloatArray:
    """``d u_A / d (gamma, a)`` (3, 2) of :func:`u_A_from_params`: with ``t = (cos gamma,
    sin gamma, a)``, ``|t| = sqrt(1 + a^2)`` and ``u = -t / |t|``, ``du/dgamma = -(-sin gamma,
    cos gamma, 0) / |t|`` (``t`` is orthogonal to its gamma derivative) and ``du/da = -e_z /
    |t| + a t / |t|^3``."""
    cg, sg = np.cos(gamma), np.sin(gamma)
    n = np.sqrt(1.0 + a * a)
    return np.array([[sg / n, a * cg / n**3],
                     [-cg / n, a * sg / n**3],
                     [0.0, -1.0 / n + a * a / n**3]])

