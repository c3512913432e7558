"""Configuration: what a run is, as keys and files, validated before anything is compiled.

- :mod:`.fields`: the one validation family (keys as tables, parsers, writers, their docs).
- :mod:`.scenario`: :class:`~.scenario.Scenario`, its sections, TOML in and out, the presets.
- :mod:`.params`: the vehicle's parameters (Table 1), its geometry and their limits.
- ``data/``: the shipped files (scenario, requirement and campaign presets), at :data:`DATA`.
"""

from pathlib import Path

DATA = Path(__file__).resolve().parent / "data"
