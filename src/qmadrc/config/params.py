"""Vehicle parameters (Table 1), geometry to mass/CoM/inertia (Eqs. 5, 7-10), derived constants.

All quantities are SI: kg, m, s, rad. ``Vehicle()`` is the paper's Table 1 vehicle; the
rotor constants ``kf``, ``km`` and ``omega_max`` are not in the paper (see docs/model.md).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

from ..errors import ParameterError

# The validators of the package are qmadrc.fields' (one family); these are their ParameterError
# forms, under the names the config dataclasses have always used.
from .fields import check_bool, check_number, check_vector, describe_range  # noqa: F401


def check_finite(field: str, value) -> float:
    """``value`` as a finite float (:func:`check_number` without bounds).

    Parameters
    ----------
    field : str
        The parameter's name, for the error message.
    value : object
        The value to check.

    Returns
    -------
    float
    """
    return check_number(field, value)


def check_positive(field: str, value) -> float:
    """``value`` as a finite float > 0.

    Parameters
    ----------
    field : str
        The parameter's name, for the error message.
    value : object
        The value to check.

    Returns
    -------
    float
    """
    return check_number(field, value, 0.0, lo_open=True)


def check_nonnegative(field: str, value) -> float:
    """``value`` as a finite float >= 0.

    Parameters
    ----------
    field : str
        The parameter's name, for the error message.
    value : object
        The value to check.

    Returns
    -------
    float
    """
    return check_number(field, value, 0.0)


# Minimum determinant allowed for the two CoM-coupling 2x2 systems (docs/model.md, Eq. 6):
# below it the accelerations would be amplified by more than 20x, i.e. the model is
# outside any regime where Eq. 6 means something.
MIN_COM_DETERMINANT = 0.05


@dataclass(frozen=True)
class Vehicle:
    """Quadrotor-manipulator rigid-body and rotor parameters (defaults: Table 1).

    Every value is checked against :attr:`LIMITS` on construction (a
    :class:`~qmadrc.errors.ParameterError` names ``vehicle.<name>``).

    Parameters
    ----------
    mass : float, default 2.0
        Total mass m (quadrotor + arm), kg.
    g : float, default 9.81
        Gravitational acceleration, m/s^2.
    Ixx, Iyy : float, default 0.018
        Roll and pitch moments of inertia, kg m^2.
    Izz : float, default 0.035
        Yaw moment of inertia, kg m^2.
    arm_length : float, default 0.45
        l, m (Table 1 "length of cross-axis"; multiplies U2, U3).
    rotor_radius : float, default 0.1905
        r, m (enters the ground effect).
    Jr : float, default 6e-3
        Rotor inertia, kg m^2 (Table 1 value, large for a rotor; gyroscopic terms).
    z_G : float, default 0.08
        CoM shift along z from the arm, m (Eq. 5).
    kf : float, default 2.5e-5
        Thrust constant, N s^2/rad^2 (not in the paper).
    km : float, default 4.0e-7
        Drag-torque constant, N m s^2/rad^2 (not in the paper).
    omega_max : float, default 700.0
        Rotor speed limit, rad/s (not in the paper).
    """

    mass: float = 2.0  # m, kg (quadrotor + arm)
    g: float = 9.81  # m/s^2
    Ixx: float = 0.018  # kg m^2
    Iyy: float = 0.018
    Izz: float = 0.035
    arm_length: float = 0.45  # l, m (Table 1 "length of cross-axis"; multiplies U2, U3)
    rotor_radius: float = 0.1905  # r, m (enters the ground effect)
    Jr: float = 6e-3  # rotor inertia, kg m^2 (Table 1 value, large for a rotor)
    z_G: float = 0.08  # CoM shift along z from the arm, m
    kf: float = 2.5e-5  # thrust constant, N s^2/rad^2 (not in the paper)
    km: float = 4.0e-7  # drag-torque constant, N m s^2/rad^2 (not in the paper)
    omega_max: float = 700.0  # rotor speed limit, rad/s (not in the paper)

    # name -> (low, high, low excluded): physically meaningful ranges, SI units. They keep every
    # derived constant (a1..a8, reciprocals, G) finite, so a run can only fail by diverging.
    LIMITS = {
        "mass": (1e-3, 1e4, False), "g": (0.0, 100.0, False), "Ixx": (1e-7, 1e4, False),
        "Iyy": (1e-7, 1e4, False), "Izz": (1e-7, 1e4, False), "arm_length": (1e-3, 100.0, False),
        "rotor_radius": (1e-3, 10.0, False), "Jr": (0.0, 10.0, False), "z_G": (-10.0, 10.0, False),
        "kf": (1e-9, 1.0, False), "km": (1e-12, 1.0, False), "omega_max": (1.0, 1e5, False),
    }

    def __post_init__(self):
        for name, (lo, hi, lo_open) in self.LIMITS.items():
            object.__setattr__(self, name, check_number(f"vehicle.{name}", getattr(self, name), lo, hi, lo_open))
        # Physical inertia tensors obey the triangle inequality; the paper's Eq. 8 does
        # not guarantee it, so it is not enforced, only positivity.

    # Derived model constants (Eq. 11 text).
    @property
    def a(self) -> tuple[float, ...]:
        """(a1, ..., a8) of Eq. 11."""
        Ixx, Iyy, Izz, l, Jr = self.Ixx, self.Iyy, self.Izz, self.arm_length, self.Jr
        return ((Iyy - Izz) / Ixx, Jr / Ixx, (Izz - Ixx) / Iyy, Jr / Iyy,
                (Ixx - Iyy) / Izz, l / Ixx, l / Iyy, 1.0 / Izz)

    @property
    def hover_thrust(self) -> float:
        """U1 that balances gravity out of ground effect, N."""
        return self.mass * self.g

    @property
    def max_thrust(self) -> float:
        """Total thrust with all four rotors at ``omega_max``, N (``4 kf omega_max^2``)."""
        return 4.0 * self.kf * self.omega_max**2

    def com_determinants(self) -> tuple[float, float]:
        """Determinants of the roll/y and pitch/x acceleration systems of Eq. 6."""
        c = self.mass * self.z_G * self.z_G
        return 1.0 + c, 1.0 - c

    def check_com_solvable(self, field: str = "vehicle.z_G") -> None:
        """Refuse a CoM shift that makes Eq. 6's roll/y or pitch/x system near-singular.

        Parameters
        ----------
        field : str, default "vehicle.z_G"
            The name the error gives the offending value.

        Raises
        ------
        qmadrc.errors.ParameterError
            If either determinant ``1 +- m z_G^2`` is below :data:`MIN_COM_DETERMINANT`.
        """
        d1, d2 = self.com_determinants()
        if min(d1, d2) < MIN_COM_DETERMINANT:
            limit = math.sqrt((1.0 - MIN_COM_DETERMINANT) / self.mass)
            raise ParameterError(
                field, self.z_G,
                f"|z_G| <= {limit:.4g} m for mass {self.mass:g} kg (the CoM-coupling "
                f"pitch/x system 1 - m z_G^2 = {d2:.4g} must be >= {MIN_COM_DETERMINANT})")

    def replace(self, **changes) -> "Vehicle":
        """A copy with some parameters changed (checked again).

        Parameters
        ----------
        **changes
            Field names and their new values.

        Returns
        -------
        Vehicle
        """
        return replace(self, **changes)

    def to_dict(self) -> dict:
        """The parameters as a dict of field name to value (SI units)."""
        return asdict(self)

    @classmethod
    def from_geometry(cls, geometry: "Geometry", **others) -> "Vehicle":
        """Mass, CoM shift and inertias from the frame/arm geometry (Eqs. 5, 7-10).

        Parameters
        ----------
        geometry : Geometry
            The frame and arm dimensions; they give ``mass``, ``z_G``, ``Ixx``, ``Iyy`` and ``Izz``.
        **others
            The other :class:`Vehicle` parameters (``g``, ``arm_length``, ``kf``, ...).

        Returns
        -------
        Vehicle
        """
        return cls(mass=geometry.mass, z_G=geometry.z_G, Ixx=geometry.inertia[0],
                   Iyy=geometry.inertia[1], Izz=geometry.inertia[2], **others)


@dataclass(frozen=True)
class Geometry:
    """Quadrotor cross frame (two cylinders) and prismatic arm (cuboid), Eqs. 5, 7-10.

    ``d1`` is the distance of the arm's centre of mass below the quadrotor's (the
    reference point d0 = 0); ``D_r`` is the arm's distance from the central axis.
    The formulas are implemented as printed in the paper, including their oddities
    (docs/model.md lists them).

    Parameters
    ----------
    m_q : float, default 1.6
        Quadrotor mass, kg.
    R_q : float, default 0.02
        Frame cylinder radius, m.
    L_q : float, default 0.45
        Frame cylinder length, m.
    m_r : float, default 0.4
        Arm mass, kg.
    W_r : float, default 0.04
        Arm width, m.
    H_r : float, default 0.04
        Arm height, m.
    L_r : float, default 0.4
        Arm length, m.
    D_r : float, default 0.0
        Arm distance from the central axis, m.
    d1 : float, default 0.4
        Arm CoM distance from the quadrotor CoM, m.
    """

    m_q: float = 1.6  # quadrotor mass, kg
    R_q: float = 0.02  # frame cylinder radius, m
    L_q: float = 0.45  # frame cylinder length, m
    m_r: float = 0.4  # arm mass, kg
    W_r: float = 0.04  # arm width, m
    H_r: float = 0.04  # arm height, m
    L_r: float = 0.4  # arm length, m
    D_r: float = 0.0  # arm distance from the central axis, m
    d1: float = 0.4  # arm CoM distance from the quadrotor CoM, m

    LIMITS = {
        "m_q": (1e-3, 1e4, False), "R_q": (1e-4, 10.0, False), "L_q": (1e-3, 100.0, False),
        "m_r": (1e-4, 1e4, False), "W_r": (1e-4, 10.0, False), "H_r": (1e-4, 10.0, False),
        "L_r": (1e-3, 100.0, False), "D_r": (0.0, 100.0, False), "d1": (-100.0, 100.0, False),
    }

    def __post_init__(self):
        for name, (lo, hi, lo_open) in self.LIMITS.items():
            object.__setattr__(self, name,
                               check_number(f"vehicle.geometry.{name}", getattr(self, name), lo, hi, lo_open))
        try:  # the derived vehicle must be one the Vehicle limits accept
            Vehicle.from_geometry(self)
        except ParameterError as e:
            raise ParameterError("vehicle.geometry", self, f"a geometry whose derived {e}") from None

    @property
    def mass(self) -> float:
        """Total mass ``m_q + m_r``, kg."""
        return self.m_q + self.m_r

    @property
    def z_G(self) -> float:
        """Eq. 5 with d0 = 0."""
        return (self.m_q * 0.0 + self.m_r * self.d1) / (self.m_q + self.m_r)

    @property
    def frame_inertia(self) -> tuple[float, float, float]:
        """Eq. 7."""
        R2, L2 = self.R_q**2, self.L_q**2
        ixy = self.m_q * (R2 / 4 + L2 / 12 + R2 / 2)
        iz = self.m_q * (R2 / 4 + L2 / 12 + R2 / 4 + L2 / 12)
        return ixy, ixy, iz

    @property
    def arm_inertia(self) -> tuple[float, float, float]:
        """Eq. 8."""
        W2, H2, L2, D2 = self.W_r**2, self.H_r**2, self.L_r**2, self.D_r**2
        return (self.m_r * (W2 / 12 + H2 / 12 + D2),
                self.m_r * (L2 / 12 + H2 / 12 + D2),
                self.m_r * (L2 / 2 + W2 / 2))

    @property
    def inertia(self) -> tuple[float, float, float]:
        """Eq. 9: the diagonal of J (Eq. 10)."""
        return tuple(q + r for q, r in zip(self.frame_inertia, self.arm_inertia))

