"""Exceptions and warnings raised by qmadrc."""

import reprlib

_repr = reprlib.Repr()
_repr.maxstring = 60
_repr.maxother = 60
_repr.maxlist = _repr.maxtuple = _repr.maxdict = 8
_repr.maxlevel = 3


def show(value) -> str:
    """A short repr of a user's value for messages (a 20 kB list is not echoed whole).

    Parameters
    ----------
    value : object
        Any value; an integer beyond 10**30 is described by its number of digits.

    Returns
    -------
    str
        At most about 60 characters per string or scalar, 8 items per container, 3 levels deep.
    """
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 10**30:
        return f"<an integer of {digits(abs(value)):,} digits>"
    return _repr.repr(value)


def digits(n: int) -> int:
    """Decimal digits of ``n`` >= 0, counted without ``str(n)`` (which Python refuses past 4300
    digits).

    Parameters
    ----------
    n : int
        A non-negative integer, of any size.

    Returns
    -------
    int
        The number of decimal digits (1 for 0).
    """
    d = max(1, int(n.bit_length() * 0.30102999566398120))  # log10(2): within one of the answer
    while d > 1 and 10 ** (d - 1) > n:
        d -= 1
    while 10**d <= n:
        d += 1
    return d


class ParameterError(ValueError):
    """A parameter is out of its allowed range; the message names the field.

    Parameters
    ----------
    field : str
        The parameter's name as the user writes it (e.g. ``"vehicle.mass"``); kept as ``field``.
    value : object
        The value refused; kept as ``value`` (shown shortened in the message).
    allowed : str
        The allowed range or set in words (e.g. ``"true or false"``); kept as ``allowed``.
    """

    def __init__(self, field: str, value, allowed: str):
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"{field} = {show(value)} is not allowed: must be {allowed}")


class ScenarioError(ValueError):
    """A scenario (TOML file or dictionary) is malformed; the message names the key."""


class ScenarioWarning(UserWarning):
    """A scenario runs, but part of it has no effect (e.g. a profile running past the run's end)."""


class InertSetting(ScenarioWarning):
    """A whole setting of a scenario has no effect (a gust that starts after the run, a ``[plant]``
    switch the chosen plant does not read): every key under it changes nothing.

    Parameters
    ----------
    message : str
        What is without effect and why, naming its key.
    setting : str
        The setting's key: an entry of an array of tables (``"gust[0]"``, ``"fault[1]"``,
        ``"payload[0]"``) or one key (``"plant.aero_at"``). A campaign refuses to vary a key
        under it (every member would be alike).
    """

    def __init__(self, message: str, setting: str):
        super().__init__(message)
        self.setting = setting


class SimulationDiverged(RuntimeError):
    """The closed loop left the physically meaningful region (non-finite or absurd states).

    Parameters
    ----------
    message : str
        The exception's message.
    time : float
        When the run stopped, s.
    state_name : str, default ""
        The state or command that left its limits (see ``state_name`` below).
    value : float or None, default None
        Its value then.
    causes : iterable of str, default ()
        Faults, gusts, turbulence and payload events at work before ``time``.
    result : qmadrc.result.Result or None, default None
        The run's log up to the divergence.

    Attributes
    ----------
    time : float
        When the run stopped, s.
    state_name : str
        The state that left its limits (one of the 12, e.g. ``"theta"``), or the command that went
        non-finite (``"U2_cmd"``).
    value : float or None
        Its value then (SI units: rad, rad/s, m, m/s; ``nan`` or ``inf`` for a non-finite one).
    causes : list of str
        Faults, gusts, turbulence and payload events at work before ``time`` (empty: look at the
        gains and the controller's model).
    result : qmadrc.result.Result or None
        The run's log up to the divergence (every period before it; from :func:`qmadrc.engine.run`,
        None from a batch), to plot or write like a finished run's.
    """

    def __init__(self, message: str, time: float, state_name: str = "", value: float | None = None,
                 causes=(), result=None):
        self.time = time
        self.state_name = state_name
        self.value = value
        self.causes = list(causes)
        self.result = result
        super().__init__(message)

    def __reduce__(self):  # picklable (to and from a worker process) with its attributes
        return (type(self), (str(self), self.time, self.state_name, self.value, self.causes, self.result))
