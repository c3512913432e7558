"""Blocks: the tables and layouts the compiled loop reads, shared by every layer above.

- :mod:`._layout`: the slots of the plant-parameter vector ``P`` and their index constants.
- :mod:`.channels`: the four controlled channels and the log's column names.
- :mod:`.sensors`: the sensor block, everything a controller may read, measured.
- :mod:`.streams`: the seeded noise streams (SplitMix64, Box-Muller, the ziggurat).
- :mod:`.actuators`: the ``[actuators]`` keys (rotor dynamics) and their slots of ``P``.
"""
