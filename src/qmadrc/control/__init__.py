"""Control: the controllers and the mission they fly.

- :mod:`.adrc`: linear ADRC's parts (the extended state observer, cancellation, PD, discretisation).
- :mod:`.kinds`: the controller kinds behind one contract (adrc, pd, pid, off, plug-ins), the
  registry and the compiled loop's one switch on the kind (``qmadrc.controllers`` is this package).
- :mod:`.position`: the position outer loop of a mission.
- :mod:`.missions`: ``[mission]`` waypoints turned into the references the loop tracks.
- :mod:`.export_c`: the scenario's controller as a dependency-free C99 module (``qmadrc export-c``).
"""
