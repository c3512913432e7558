"""Index layout of the flat float64 plant-parameter vector used by the compiled kernels.

One vector ``P`` per simulated vehicle. :func:`qmadrc.plant.pack` writes the *primary*
parameters (what a scenario states: mass, inertias, lengths, coefficients, switches) and the
compiled :func:`qmadrc.plant.derive` computes every *derived* term from them (a1..a8 of
Eq. 11, reciprocals, the ground-effect pole, the wind's sin/cos split). A kernel that changes a
primary parameter during a run (a moving arm, a payload) calls ``derive`` again; nothing about
the vehicle is computed in Python. Kernels read ``P`` by these module-level integer constants
(numba freezes them at compile time). Disturbances that are switched off are packed as zeros
(drag, wind) or by a flag (ground effect, CoM coupling, ground contact).
"""

# --- primary parameters ---
M = 0  # mass, kg
GRAV = 1  # gravity, m/s^2
IXX = 2
IYY = 3
IZZ = 4
ARM_L = 5  # l of Eq. 11 (multiplies U2, U3), m
JR = 6  # rotor inertia, kg m^2
ZG_TRUE = 7  # the vehicle's CoM shift along z, m
COM_ON = 8  # Eq. 6 CoM coupling switch
KF = 9
KM = 10
OMEGA_MAX = 11
ROTOR_R = 12
DRAG = 13  # six coefficients, 13..18, per velocity state (dphi dtheta dpsi dz dx dy)
GE_ON = 19
GE_RHO = 20
GE_HSKID = 21  # rotor height above the ground when the skids touch it, m
WIND_N = 22  # angular frequency n of Eq. 4, rad/s
WIND_ALPHA = 23  # 23..28
WIND_BETA = 29  # 29..34
WIND_PHASE = 35  # 35..40
CONTACT_ON = 41
NPRIMARY = 42
# --- derived by plant.derive (never written by Python) ---
ZG = 42  # CoM shift used by the Eq. 6 coupling (0 when the coupling is off), m
A1 = 43  # a1..a8 occupy 43..50
GE_ZSTAR2 = 51  # squared pole height rho r^2 / 16, m^2
WIND_BC = 52  # beta_i cos(phase_i), 52..57
WIND_BS = 58  # beta_i sin(phase_i), 58..63
# Reciprocals the kernels multiply by (divisions are slow in the hot loop).
INV_M = 64
INV_DET1 = 65  # 1 / (1 + m zG^2), roll/y pair of Eq. 6
INV_DET2 = 66  # 1 / (1 - m zG^2), pitch/x pair
INV_KF = 67
INV_KM = 68
SIZE = 69

# State indices (Eq. 11 order).
PHI, DPHI, THETA, DTHETA, PSI, DPSI, Z, DZ, X, DX, Y, DY = range(12)
STATE_NAMES = ("phi", "dphi", "theta", "dtheta", "psi", "dpsi", "z", "dz", "x", "dx", "y", "dy")
