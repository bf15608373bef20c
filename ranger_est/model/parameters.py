"""Physical parameters of the double-pendulum model of the Cornell Ranger (paper, Section 2).

The outer leg pair is a rigid bar pivoting at its foot contact O; the inner leg pair is a rigid
bar pivoting at the hip A, a distance ``l`` from O. All values are SI.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from ..errors import ParameterError


@dataclass(frozen=True)
class RobotParameters:
    """Double-pendulum parameters; defaults are the paper's Table 1 ("as measured during assembly").

    Attributes
    ----------
    m_a : float
        Outer leg-pair mass, kg (Table 1: 3.135).
    m_b : float
        Inner leg-pair mass, kg (Table 1: 2.4015).
    I_a : float
        Outer moment of inertia about its own centre of mass, kg m^2 (Table 1: 0.2857).
    I_b : float
        Inner moment of inertia about its own centre of mass, kg m^2 (Table 1: 0.2607).
    a : float
        Distance from the foot contact O to the outer centre of mass, m (Table 1: 0.835).
    b : float
        Distance from the hip A to the inner centre of mass, m (Table 1: 0.217).
    l : float
        Leg length of the pendulum model, foot contact O to hip A, m (Table 1: 1). Not
        ``WalkerGeometry.leg_length_m`` (hip to ankle joint, 0.96 m, the feet's kinematics).
    g : float
        Local gravitational acceleration, m/s^2 (Table 1: 9.81); the accelerometer's nominal
        ``gravity_m_s2`` is the same quantity. Not ``sensors.parameters.G_STANDARD`` (9.80665,
        standard gravity: the unit "g" of datasheets).
    """

    m_a: float = 3.135
    m_b: float = 2.4015
    I_a: float = 0.2857
    I_b: float = 0.2607
    a: float = 0.835
    b: float = 0.217
    l: float = 1.0
    g: float = 9.81

    def __post_init__(self) -> None:
        for name in ("m_a", "m_b", "I_a", "I_b", "l", "g"):
            value = getattr(self, name)
            if not (value > 0.0) or value != value or value == float("inf"):
                raise ParameterError(f"RobotParameters.{name} must be a positive finite number, got {value!r}")
        for name in ("a", "b"):
            value = getattr(self, name)
            if not (0.0 <= value <= self.l):
                raise ParameterError(
                    f"RobotParameters.{name} must lie between 0 and l = {self.l} m, got {value!r}"
                )

    # Derived quantities of Section 2 (symbols as printed, with Mg2 corrected; see docs/model.md).
    @property
    def I11(self) -> float:
        """I11 = I_a + I_b + m_a a^2 + m_b (l - b)^2, kg m^2 (Section 2)."""
        return self.I_a + self.I_b + self.m_a * self.a**2 + self.m_b * (self.l - self.b) ** 2

    @property
    def I12(self) -> float:
        """I12 = I_b + m_b (b^2 - l b), kg m^2 (Section 2)."""
        return self.I_b + self.m_b * (self.b**2 - self.l * self.b)

    @property
    def I22(self) -> float:
        """I22 = I_b + m_b b^2, kg m^2 (Section 2)."""
        return self.I_b + self.m_b * self.b**2

    @property
    def Mg1(self) -> float:
        """Mg1 = -g [a m_a + m_b (l - b)], N m/rad (Section 2)."""
        return -self.g * (self.a * self.m_a + self.m_b * (self.l - self.b))

    @property
    def Mg2(self) -> float:
        """Mg2 = g b m_b, N m/rad.

        The paper prints ``Mg2 = b m_b``; the factor g is missing there (a transcription error:
        Eq. 1 and Eq. 2 both carry ``b m_b g sin(theta + phi)``, whose linearization is g b m_b).
        """
        return self.g * self.b * self.m_b

    @property
    def total_mass(self) -> float:
        """m_a + m_b, kg."""
        return self.m_a + self.m_b

    def with_foot_mass(self, delta_m: float) -> RobotParameters:
        """Add a point mass at the bottom (foot end) of the inner (swing) leg (Section 4.5, dm2).

        The point mass sits a distance ``l`` from the hip, on the inner leg's axis. The inner
        leg's mass, centre-of-mass distance ``b`` and inertia ``I_b`` about its new centre of mass
        are updated by the parallel-axis theorem.

        Parameters
        ----------
        delta_m : float
            Added mass, kg (>= 0; the paper's final design uses 0.2).
        """
        if not (delta_m >= 0.0) or delta_m == float("inf"):
            raise ParameterError(f"delta_m must be a non-negative finite mass in kg, got {delta_m!r}")
        if delta_m == 0.0:
            return self
        m_new = self.m_b + delta_m
        b_new = (self.m_b * self.b + delta_m * self.l) / m_new
        I_new = self.I_b + self.m_b * (b_new - self.b) ** 2 + delta_m * (self.l - b_new) ** 2
        return replace(self, m_b=m_new, b=b_new, I_b=I_new)


#: The robot of Table 1, the shared default of the simulation functions.
TABLE1_ROBOT = RobotParameters()
