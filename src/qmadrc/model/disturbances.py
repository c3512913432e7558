"""Disturbance models: drag (Eq. 1), ground effect (Eqs. 2-3), wind (Eq. 4), CoM coupling (Eq. 6).

Each has a small frozen config class (validated on construction) and, where the plant
evaluates it, a compiled kernel that reads the packed parameter vector. The kernels here
are the only implementation of these equations; the plant calls them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..blocks import _layout as L
from ..errors import ParameterError
from ..config.params import check_bool, check_number, check_vector

# Largest ground-effect gain allowed on the ground (at the skid height): G <= G_MAX means
# the skid height must sit at least 1/sqrt(1 - 1/G_MAX) = 1.054x above the pole.
G_MAX = 10.0


def ground_effect_pole(rotor_radius: float, rho: float) -> float:
    """Rotor height z* = r sqrt(rho) / 4 at which Eq. 3 is infinite, m.

    Parameters
    ----------
    rotor_radius : float
        r, m.
    rho : float
        Eq. 3's ground-effect coefficient (dimensionless).

    Returns
    -------
    float
    """
    return rotor_radius * math.sqrt(rho) / 4.0


def min_skid_height(rotor_radius: float, rho: float) -> float:
    """Smallest skid height for which G stays <= G_MAX on the ground, m.

    Parameters
    ----------
    rotor_radius : float
        r, m.
    rho : float
        Eq. 3's ground-effect coefficient (dimensionless).

    Returns
    -------
    float
    """
    return ground_effect_pole(rotor_radius, rho) / math.sqrt(1.0 - 1.0 / G_MAX)


@dataclass(frozen=True)
class Drag:
    """Linear drag, Eq. 1: acceleration -k_i * velocity_i on each of the six velocity states.

    ``k`` is one coefficient for all channels or six (roll, pitch, yaw, z, x, y), in 1/s.

    Parameters
    ----------
    enabled : bool, default True
        The drag acts (``disturbances.drag``).
    k : float or tuple of float, default 0.3729
        The coefficients, 1/s, each in [0, 1e3] (``disturbances.drag_k``); stored as six.
    """

    enabled: bool = True
    k: float | tuple = 0.3729

    def __post_init__(self):
        check_bool("disturbances.drag", self.enabled)
        object.__setattr__(self, "k", check_vector("disturbances.drag_k", self.k, 6, lo=0.0, hi=1e3))

    @property
    def effective(self) -> tuple[float, ...]:
        """The six coefficients in effect, 1/s: ``k``, or zeros when the drag is off."""
        return self.k if self.enabled else (0.0,) * 6


@dataclass(frozen=True)
class GroundEffect:
    """Thrust gain G(z_r) = 1 / (1 - rho (r / (4 z_r))^2), Eq. 3.

    The rotor height is z_r = max(z, 0) + skid_height: z is the height of the skids above
    the ground (z = 0 landed) and skid_height the rotor plane above the skids' bottom. The
    skid height must put the rotors above the pole (see :func:`min_skid_height`).

    Parameters
    ----------
    enabled : bool, default True
        The ground effect acts (``disturbances.ground_effect``).
    rho : float, default 8.6
        Eq. 3's coefficient, dimensionless, in [0, 1e3] (``disturbances.ground_effect_rho``).
    skid_height : float, default 0.25
        Rotor plane above the skids' bottom, m, in [1e-3, 100] (``disturbances.skid_height``).
    """

    enabled: bool = True
    rho: float = 8.6
    skid_height: float = 0.25

    def __post_init__(self):
        check_bool("disturbances.ground_effect", self.enabled)
        object.__setattr__(self, "rho", check_number("disturbances.ground_effect_rho", self.rho, 0.0, 1e3))
        object.__setattr__(self, "skid_height",
                           check_number("disturbances.skid_height", self.skid_height, 1e-3, 100.0))

    def check_against(self, rotor_radius: float) -> None:
        """Refuse a skid height that puts the rotors of radius ``rotor_radius`` too near the pole.

        Parameters
        ----------
        rotor_radius : float
            The vehicle's rotor radius r, m.

        Raises
        ------
        qmadrc.errors.ParameterError
            Naming ``disturbances.skid_height`` when the ground effect is on and it is below
            :func:`min_skid_height`.
        """
        if not self.enabled:
            return
        hmin = min_skid_height(rotor_radius, self.rho)
        if self.skid_height < hmin:
            raise ParameterError(
                "disturbances.skid_height", self.skid_height,
                f">= {hmin:.4g} m: the ground-effect pole sits at z_r = r sqrt(rho)/4 = "
                f"{ground_effect_pole(rotor_radius, self.rho):.4g} m (r = {rotor_radius:g} m, "
                f"rho = {self.rho:g}) and G on the ground must stay <= {G_MAX:g}")


@dataclass(frozen=True)
class Wind:
    """Wind as an acceleration alpha_i + beta_i sin(n t + phase_i) on each velocity state (Eq. 4).

    Channels: roll, pitch, yaw (rad/s^2), z, x, y (m/s^2); each of alpha, beta, phase is
    one number for all channels or six. ``n`` (rad/s) is not given in the paper.

    Parameters
    ----------
    enabled : bool, default True
        The wind acts (``disturbances.wind``).
    alpha : float or tuple of float, default 0.1
        Constant part, rad/s^2 or m/s^2 per channel, each in [-1e3, 1e3].
    beta : float or tuple of float, default 1.0
        Amplitude of the sine, same units and range.
    frequency : float, default 1.0
        n, rad/s, in [0, 1e4].
    phase : float or tuple of float, default 0.0
        phase_i, rad, each in [-1e3, 1e3].
    """

    enabled: bool = True
    alpha: float | tuple = 0.1
    beta: float | tuple = 1.0
    frequency: float = 1.0
    phase: float | tuple = 0.0

    def __post_init__(self):
        check_bool("disturbances.wind", self.enabled)
        # Accelerations up to 1e3 (m/s^2 or rad/s^2): far beyond any flyable wind, still finite.
        object.__setattr__(self, "alpha", check_vector("disturbances.wind_alpha", self.alpha, 6, lo=-1e3, hi=1e3))
        object.__setattr__(self, "beta", check_vector("disturbances.wind_beta", self.beta, 6, lo=-1e3, hi=1e3))
        object.__setattr__(self, "phase", check_vector("disturbances.wind_phase", self.phase, 6, lo=-1e3, hi=1e3))
        object.__setattr__(self, "frequency", check_number("disturbances.wind_frequency", self.frequency, 0.0, 1e4))


@dataclass(frozen=True)
class Disturbances:
    """All disturbance switches and parameters of the plant.

    Parameters
    ----------
    drag : Drag, default Drag()
        Eq. 1.
    ground_effect : GroundEffect, default GroundEffect()
        Eqs. 2-3.
    wind : Wind, default Wind()
        Eq. 4.
    com_coupling : bool, default True
        The CoM-shift coupling of Eq. 6.
    ground_contact : bool, default True
        A ground at z = 0 the skids stand on.
    """

    drag: Drag = Drag()
    ground_effect: GroundEffect = GroundEffect()
    wind: Wind = Wind()
    com_coupling: bool = True
    ground_contact: bool = True

    def __post_init__(self):
        for name, cls in (("drag", Drag), ("ground_effect", GroundEffect), ("wind", Wind)):
            if not isinstance(getattr(self, name), cls):
                raise ParameterError(f"disturbances.{name}", getattr(self, name), f"a {cls.__name__}")
        check_bool("disturbances.com_coupling", self.com_coupling)
        check_bool("disturbances.ground_contact", self.ground_contact)

    @classmethod
    def none(cls) -> "Disturbances":
        """Every disturbance off (ground contact kept)."""
        return cls(Drag(False), GroundEffect(False), Wind(False), False, True)


# --- compiled kernels ------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def ground_effect_gain(z, P):
    """G at skid height z: Eq. 3 at rotor height z_r = max(z, 0) + skid_height; 1 when off.

    Written as G = z_r^2 / (z_r^2 - z*^2) with the pole z*^2 = rho r^2 / 16 packed once:
    the same function with one division instead of two.

    Parameters
    ----------
    z : float
        Skid height above the ground, m.
    P : numpy.ndarray
        The packed plant vector (its ``GE_*`` slots).

    Returns
    -------
    float
        G, dimensionless (>= 1).
    """
    if P[L.GE_ON] == 0.0:
        return 1.0
    zr = (z if z > 0.0 else 0.0) + P[L.GE_HSKID]
    zr2 = zr * zr
    return zr2 / (zr2 - P[L.GE_ZSTAR2])


@njit(cache=True, error_model="numpy")
def wind_from_phase(s, c, P):
    """Eq. 4 from s = sin(n t), c = cos(n t): beta sin(nt + ph) = (beta cos ph) s + (beta sin ph) c,
    so one sin/cos pair serves all six channels.

    Parameters
    ----------
    s : float
        sin(n t).
    c : float
        cos(n t).
    P : numpy.ndarray
        The packed plant vector (its ``WIND_*`` slots).

    Returns
    -------
    tuple of float
        The six wind accelerations: roll, pitch, yaw (rad/s^2), z, x, y (m/s^2).
    """
    return (P[L.WIND_ALPHA] + s * P[L.WIND_BC] + c * P[L.WIND_BS],
            P[L.WIND_ALPHA + 1] + s * P[L.WIND_BC + 1] + c * P[L.WIND_BS + 1],
            P[L.WIND_ALPHA + 2] + s * P[L.WIND_BC + 2] + c * P[L.WIND_BS + 2],
            P[L.WIND_ALPHA + 3] + s * P[L.WIND_BC + 3] + c * P[L.WIND_BS + 3],
            P[L.WIND_ALPHA + 4] + s * P[L.WIND_BC + 4] + c * P[L.WIND_BS + 4],
            P[L.WIND_ALPHA + 5] + s * P[L.WIND_BC + 5] + c * P[L.WIND_BS + 5])


def ground_effect_curve(z_r, rotor_radius: float = 0.1905, rho: float = 8.6):
    """Eq. 3 as printed, over rotor heights ``z_r`` (NaN at and below the pole); for plots.

    Parameters
    ----------
    z_r : array_like
        Rotor heights above the ground, m.
    rotor_radius : float, default 0.1905
        r, m.
    rho : float, default 8.6
        Eq. 3's coefficient, dimensionless.

    Returns
    -------
    numpy.ndarray
        G at each height.
    """
    z_r = np.asarray(z_r, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        G = 1.0 / (1.0 - rho * (rotor_radius / (4.0 * z_r)) ** 2)
    return np.where(z_r > ground_effect_pole(rotor_radius, rho), G, np.nan)


__all__ = ["Drag", "GroundEffect", "Wind", "Disturbances", "ground_effect_gain", "wind_from_phase",
           "ground_effect_pole", "min_skid_height", "ground_effect_curve", "G_MAX"]
