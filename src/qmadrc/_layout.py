"""Index layout of the flat float64 plant-parameter vector used by the compiled kernels.

One vector ``P`` per simulated vehicle, built once by :func:`qmadrc.plant.pack`. Kernels
read it by these module-level integer constants (numba freezes them at compile time).
Disturbances that are switched off are packed as zeros (drag, wind, CoM coupling) or by a
flag (ground effect), so the kernels carry no configuration objects.
"""

M = 0  # mass, kg
GRAV = 1  # gravity, m/s^2
ZG = 2  # CoM shift used by the Eq. 6 coupling (0 when the coupling is off), m
A1 = 3  # a1..a8 occupy 3..10
KF = 11
KM = 12
OMEGA_MAX = 13
ROTOR_R = 14
DRAG = 15  # six coefficients, 15..20, per velocity state (dphi dtheta dpsi dz dx dy)
GE_ON = 21
GE_ZSTAR2 = 22  # squared pole height rho r^2 / 16, m^2
GE_HSKID = 23  # rotor height above the ground when the skids touch it, m
WIND_N = 24  # angular frequency n of Eq. 4, rad/s
WIND_ALPHA = 25  # 25..30
WIND_BC = 31  # beta_i cos(phase_i), 31..36
WIND_BS = 37  # beta_i sin(phase_i), 37..42
CONTACT_ON = 43
# Reciprocals the kernels multiply by (divisions are slow in the hot loop).
INV_M = 44
INV_DET1 = 45  # 1 / (1 + m zG^2), roll/y pair of Eq. 6
INV_DET2 = 46  # 1 / (1 - m zG^2), pitch/x pair
INV_KF = 47
INV_KM = 48
SIZE = 49

# State indices (Eq. 11 order).
PHI, DPHI, THETA, DTHETA, PSI, DPSI, Z, DZ, X, DX, Y, DY = range(12)
STATE_NAMES = ("phi", "dphi", "theta", "dtheta", "psi", "dpsi", "z", "dz", "x", "dx", "y", "dy")
