"""The physics: the plants and what acts on them, compiled.

- :mod:`.plant`: the quadrotor-manipulator plant (Eqs. 6 and 11-13, RK4) and its packing.
- :mod:`.rigid`: the rigid-body plant (Newton-Euler with a quaternion).
- :mod:`.arm`: the arm's keys (``[arm]``, ``[[arm.link]]``), its profiles and the payload events.
- :mod:`.multibody`: the arm as a floating-base chain of links on the rigid plant.
- :mod:`.disturbances`: drag, ground effect, wind (Eq. 4) and CoM coupling.
- :mod:`.wind`: gusts and Dryden turbulence.
- :mod:`.faults`: the ``[[fault]]`` tables (actuator and sensor faults).
- :mod:`.actuators`: rotor dynamics between the mixer and the plant (lag, slew, delay, quantiser).
"""
