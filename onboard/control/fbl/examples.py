"""The two example systems of the FBL-RMPC: a 2-state running example and a flexible joint.

Both are single-input, full-state linearisable (relative degree = n). Parameters are chosen
here (the dissertation chapter's values are not at hand); each class states its units.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from onboard.control.fbl.design import FblConfig, FblContract
from onboard.control.fbl.interval import asin, cos, sin, sqrt
from onboard.control.fbl.system import FeedbackLinearizable


@dataclass
class RunningExample(FeedbackLinearizable):
    r"""ẋ₁ = a sin x₂,  ẋ₂ = −x₁² + u  (the textbook example of Khalil, *Nonlinear Systems*, §13.2).

    z = T(x) = (x₁, a sin x₂) gives ż₁ = z₂, ż₂ = a cos x₂ (u − x₁²): φ(z) = −z₁² √(a² − z₂²),
    γ(z) = √(a² − z₂²), valid for |x₂| < π/2 (|z₂| < a). Dimensionless units, time in s.
    The constraint box keeps |z₂| ≤ 0.5 a (|x₂| ≤ 0.52 rad), where γ ≥ 0.87 a; |u| ≤ 6.
    """

    a: float = 2.0
    name: str = "running-example"
    n: int = 2
    z_lo: np.ndarray = field(default_factory=lambda: np.array([-1.5, -1.0]))
    z_hi: np.ndarray = field(default_factory=lambda: np.array([1.5, 1.0]))
    u_lo: float = -6.0
    u_hi: float = 6.0
    state_names: tuple[str, ...] = ("x1", "x2")

    def xdot(self, x, u):
        return [self.a * sin(x[1]), -x[0] ** 2 + u]

    def T(self, x):
        return [x[0], self.a * sin(x[1])]

    def T_inv(self, z):
        return [z[0], asin(z[1] * (1.0 / self.a))]

    def jac_T(self, x):
        return [[1.0, 0.0], [0.0, self.a * cos(x[1])]]

    def _root(self, z):
        return sqrt(self.a ** 2 - z[1] ** 2)

    def phi(self, z):
        return -(z[0] ** 2) * self._root(z)

    def gamma(self, z):
        return self._root(z)

    def v_range(self, z, u):
        # φ + γ u = γ (u − z₁²): one occurrence of γ, so the enclosure is tight.
        return self._root(z) * (u - z[0] ** 2)

    def grad_phi(self, z):
        root = self._root(z)
        return [-2.0 * z[0] * root, z[0] ** 2 * z[1] / root]

    def grad_gamma(self, z):
        return [0.0 * z[0], -z[1] / self._root(z)]


@dataclass
class FlexibleJointManipulator(FeedbackLinearizable):
    r"""Single-link flexible-joint manipulator (Spong's model), link in a vertical plane.

    State x = (q₁, q̇₁, q₂, q̇₂): link angle and rate, motor angle and rate (rad, rad/s);
    input u: motor torque (N·m). With link inertia I, motor inertia J, M g L the gravity
    torque scale and k the joint stiffness::

        I q̈₁ + M g L sin q₁ + k (q₁ − q₂) = 0,      J q̈₂ − k (q₁ − q₂) = u.

    With a = MgL/I, b = k/I, c = k/J, d = 1/J the output q₁ has relative degree 4:
    z = (q₁, q̇₁, q̈₁, q₁⁽³⁾) with z₃ = −a sin q₁ − b (q₁ − q₂), z₄ = −a cos q₁ q̇₁ − b (q̇₁ − q̇₂),
    and ż₄ = φ(z) + b d u with φ(z) = a z₂² sin z₁ − (a cos z₁ + b + c) z₃ − a c sin z₁.
    Defaults: I = J = 1 kg·m², MgL = 5 N·m, k = 25 N·m/rad, |u| ≤ 60 N·m; the constraint box
    |q₁| ≤ 1 rad, |q̇₁| ≤ 2 rad/s, |q̈₁| ≤ 10 rad/s², |q₁⁽³⁾| ≤ 50 rad/s³.
    """

    inertia_link: float = 1.0
    inertia_motor: float = 1.0
    mgl: float = 5.0
    stiffness: float = 25.0
    name: str = "flexible-joint"
    n: int = 4
    z_lo: np.ndarray = field(default_factory=lambda: np.array([-1.0, -2.0, -10.0, -50.0]))
    z_hi: np.ndarray = field(default_factory=lambda: np.array([1.0, 2.0, 10.0, 50.0]))
    u_lo: float = -60.0
    u_hi: float = 60.0
    state_names: tuple[str, ...] = ("q1", "q1_rate", "q2", "q2_rate")

    @property
    def coefficients(self) -> tuple[float, float, float, float]:
        """(a, b, c, d) = (MgL/I, k/I, k/J, 1/J)."""
        return (self.mgl / self.inertia_link, self.stiffness / self.inertia_link,
                self.stiffness / self.inertia_motor, 1.0 / self.inertia_motor)

    def xdot(self, x, u):
        a, b, c, d = self.coefficients
        deflection = x[0] - x[2]
        return [x[1], -a * sin(x[0]) - b * deflection, x[3], c * deflection + d * u]

    def T(self, x):
        a, b, _, _ = self.coefficients
        return [x[0], x[1], -a * sin(x[0]) - b * (x[0] - x[2]), -a * cos(x[0]) * x[1] - b * (x[1] - x[3])]

    def T_inv(self, z):
        a, b, _, _ = self.coefficients
        return [z[0], z[1], z[0] + (z[2] + a * sin(z[0])) * (1.0 / b),
                z[1] + (z[3] + a * cos(z[0]) * z[1]) * (1.0 / b)]

    def jac_T(self, x):
        a, b, _, _ = self.coefficients
        zero = 0.0 * x[0]
        return [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0],
                [-a * cos(x[0]) - b, zero, b, 0.0],
                [a * sin(x[0]) * x[1], -a * cos(x[0]) - b, 0.0, b]]

    def phi(self, z):
        a, b, c, _ = self.coefficients
        return a * z[1] ** 2 * sin(z[0]) - (a * cos(z[0]) + b + c) * z[2] - a * c * sin(z[0])

    def gamma(self, z):
        a, b, c, d = self.coefficients
        return b * d + 0.0 * z[0]

    def grad_phi(self, z):
        a, b, c, _ = self.coefficients
        return [a * z[1] ** 2 * cos(z[0]) + a * sin(z[0]) * z[2] - a * c * cos(z[0]),
                2.0 * a * z[1] * sin(z[0]),
                -(a * cos(z[0]) + b + c),
                0.0 * z[0]]

    def grad_gamma(self, z):
        return [0.0 * z[0]] * 4


def running_example_setup() -> tuple[RunningExample, FblConfig]:
    """The running example at 50 Hz (inner loop 1 kHz), horizon 0.6 s, three estimator settings
    with errors 0.005/0.01/0.02 on both states and costs 3/2/1 W, |w| ≤ 0.05 on the input;
    regulated to x₁ = 0.9 (0.6 of the way to its bound)."""
    contracts = [FblContract("fine", (0.005, 0.005), 3.0), FblContract("mid", (0.01, 0.01), 2.0),
                 FblContract("coarse", (0.02, 0.02), 1.0)]
    cfg = FblConfig(period_s=0.02, inner_period_s=0.001, horizon=30, poles_rad_s=(2.0, 4.0), q=(10.0, 0.1),
                    r=1e-4, contracts=contracts, alpha=0.01, disturbance_u=0.05, setpoint_z1=0.9)
    return RunningExample(), cfg


def flexible_joint_setup() -> tuple[FlexibleJointManipulator, FblConfig]:
    """The manipulator at 50 Hz (inner loop 1 kHz), horizon 0.6 s, three encoder settings
    (angles 0.5/1/2 mrad, rates 5/10/20 mrad/s; costs 3/2/1 W), |w| ≤ 0.2 N·m of torque;
    regulated to the link angle q₁ = 0.6 rad (held against gravity)."""
    contracts = [FblContract("fine", (0.0005, 0.005, 0.0005, 0.005), 3.0),
                 FblContract("mid", (0.001, 0.01, 0.001, 0.01), 2.0),
                 FblContract("coarse", (0.002, 0.02, 0.002, 0.02), 1.0)]
    cfg = FblConfig(period_s=0.02, inner_period_s=0.001, horizon=30, poles_rad_s=(2.0, 4.0, 6.0, 8.0),
                    q=(10.0, 0.1, 0.001, 1e-5), r=1e-7, contracts=contracts, alpha=0.01, disturbance_u=0.2,
                    setpoint_z1=0.6)
    return FlexibleJointManipulator(), cfg


EXAMPLES = {"running-example": running_example_setup, "flexible-joint": flexible_joint_setup}

