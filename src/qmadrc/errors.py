"""Exceptions and warnings raised by qmadrc."""

import reprlib

_repr = reprlib.Repr()
_repr.maxstring = 60
_repr.maxother = 60
_repr.maxlist = _repr.maxtuple = _repr.maxdict = 8
_repr.maxlevel = 3


def show(value) -> str:
    """A short repr of a user's value for messages (a 20 kB list is not echoed whole)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 10**30:
        return f"<an integer of {len(str(abs(value)))} digits>"
    return _repr.repr(value)


class ParameterError(ValueError):
    """A parameter is out of its allowed range; the message names the field."""

    def __init__(self, field: str, value, allowed: str):
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"{field} = {show(value)} is not allowed: must be {allowed}")


class ScenarioError(ValueError):
    """A scenario (TOML file or dictionary) is malformed; the message names the key."""


class ScenarioWarning(UserWarning):
    """A scenario runs, but part of it has no effect (e.g. a profile running past the run's end)."""


class SimulationDiverged(RuntimeError):
    """The closed loop left the physically meaningful region (non-finite or absurd states)."""

    def __init__(self, message: str, time: float, state_name: str = ""):
        self.time = time
        self.state_name = state_name
        super().__init__(message)
