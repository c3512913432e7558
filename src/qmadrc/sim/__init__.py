"""Simulation: the compiled closed loop and what a run gives back.

- :mod:`.engine`: the fixed-step closed loop, compiled end to end; ``run``.
- :mod:`.batch`: many scenarios in one compiled call, across cores.
- :mod:`.result`: the logged signals of a run, by name, with CSV output.
- :mod:`.metrics`: step-response characteristics and error integrals, online and from a log.
"""
