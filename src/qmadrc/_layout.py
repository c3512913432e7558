"""Index layout of the flat float64 plant-parameter vector used by the compiled kernels.

One vector ``P`` per simulated vehicle. :func:`qmadrc.plant.pack` writes the *primary*
parameters (what a scenario states: mass, inertias, lengths, coefficients, switches) and
:func:`qmadrc.plant.derive` computes every *derived* term from them (a1..a8 of Eq. 11,
reciprocals, the ground-effect pole, the wind's sin/cos split). A kernel that changes a
primary parameter during a run (a moving arm, a payload) calls the compiled
``derive_inertial`` again, the same code ``derive`` runs when packing. Kernels read ``P`` by these module-level integer constants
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
# The moving arm and payloads (qmadrc.arm): a switch, the values the arm's changes are applied
# to, the arm's constants, and the program's sizes; the program itself (knot times, extensions,
# then mass, grasp and release time per payload) follows the fixed layout, from index SIZE.
ARM_ON = 42
ARM_M0 = 43  # mass, CoM shift and inertias with the arm at ARM_DREF and no payload
ARM_ZG0 = 44
ARM_I0 = 45  # 45..47
ARM_MR = 48  # the arm's (moving) mass, kg
ARM_DREF = 49  # the extension at which ARM_M0.. hold, m
ARM_DREF2 = 50  # the squared distance the parallel-axis term is taken from, m^2
ARM_TIP = 51  # payload below the arm's CoM (L_r / 2), m
ARM_DR2 = 52  # D_r^2, m^2
ARM_KPA = 53  # 1: textbook parallel-axis term m_r d1^2 in Ixx, Iyy; 0: Eq. 8 as printed
ARM_REACT = 54  # the arm's reaction on the body (momentum)
ARM_JDOT = 55  # the rate-of-inertia term (d/dt J) omega
ARM_FF = 56  # the controller's model follows the changes (feed-forward)
ARM_SHAPE = 57  # 0 piecewise linear, 1 minimum jerk between knots
ARM_NK = 58  # knots in the extension profile
ARM_NPL = 59  # payloads
# Faults (qmadrc.faults): rotor i delivers ROTOR_EFF[i] of its thrust and drag torque from
# ROTOR_T0[i] to ROTOR_T1[i] (healthy outside; FAULT_ON says whether any rotor has a fault).
ROTOR_EFF = 60  # 60..63
ROTOR_T0 = 64  # 64..67
ROTOR_T1 = 68  # 68..71
FAULT_ON = 72
# Wind additions (qmadrc.wind): gusts and Dryden turbulence, a wind velocity that acts through
# the translational drag of Eq. 1.
GUST_N = 73  # gusts in use
GUST = 74  # NGUST x (axis 0/1/2 = x/y/z, amplitude m/s, start s, duration s): 74..105
NGUST = 8
TURB_ON = 106
TURB_SEED = 107  # the turbulence stream's seed (an integer below 2^53, stored exactly)
TURB = 108  # per axis x, y, z: Phi (2x2), chol(Qd) (3: l11, l21, l22), c (2), chol(Pinf) (3): 108..143
TURB_AXIS = 12
NPRIMARY = 144
# --- derived by plant.derive (never written by Python) ---
ZG = 144  # CoM shift used by the Eq. 6 coupling (0 when the coupling is off), m
A1 = 145  # a1..a8 occupy 145..152
GE_ZSTAR2 = 153  # squared pole height rho r^2 / 16, m^2
WIND_BC = 154  # beta_i cos(phase_i), 154..159
WIND_BS = 160  # beta_i sin(phase_i), 160..165
# Reciprocals the kernels multiply by (divisions are slow in the hot loop).
INV_M = 166
INV_DET1 = 167  # 1 / (1 + m zG^2), roll/y pair of Eq. 6
INV_DET2 = 168  # 1 / (1 - m zG^2), pitch/x pair
INV_KF = 169
INV_KM = 170
# --- the arm's state, written by arm.update at every RK4 stage (zero without an arm) ---
ARM_T = 171  # time of the last update, s
ARM_CUR = 172  # profile segment the last update was in
ARM_D1 = 173  # extension d1, m
ARM_MP = 174  # attached payload mass, kg
ARM_ACC = 175  # the arm's reaction along the thrust axis, m/s^2 (specific force)
ARM_JX = 176  # (d/dt Ixx) / Ixx, 1/s
ARM_JY = 177  # (d/dt Iyy) / Iyy, 1/s
# --- the wind velocity of gusts and turbulence, written by the engine every control period ---
WV_X = 178  # m/s, world frame; held over the period
WV_Y = 179
WV_Z = 180
# --- the plant model ([plant], qmadrc.rigid; primary, written by rigid.apply after plant.pack) ---
RIGID_ON = 181  # 1: the rigid-body plant (qmadrc.rigid) replaces Eqs. 6, 11
COM_PRINTED = 182  # 1: Eq. 6's coupling transcribed from the printed z-down axes (plant.com_form)
AERO_HUB = 183  # 1: the rigid body's translational drag and wind act at the rotor hub (plant.aero_at)
SIZE = 184
ARM_PROGRAM = SIZE  # knot times (ARM_NK), extensions (ARM_NK), then (mass, grasp, release) per payload

# State indices (Eq. 11 order).
PHI, DPHI, THETA, DTHETA, PSI, DPSI, Z, DZ, X, DX, Y, DY = range(12)
STATE_NAMES = ("phi", "dphi", "theta", "dtheta", "psi", "dpsi", "z", "dz", "x", "dx", "y", "dy")
