"""``qmadrc export-c``: the scenario's controller as a dependency-free C99 module.

``register(sub)`` adds the subcommand to the CLI's argparse subparsers (``cli.build_parser``
calls it). A scenario the module cannot carry (a plug-in kind, the arm's feed-forward) raises
:class:`~qmadrc.errors.ScenarioError` naming the reason, which ``cli.main`` turns into exit 2
with nothing written; ``--out`` is written whole or not at all (``_output.staged``).
"""

from __future__ import annotations

import sys

from .._output import check_out, staged
from .cli_shared import load_scenario

__all__ = ["register", "cmd_export_c"]


def cmd_export_c(args) -> int:
    """``qmadrc export-c``: write ``qmadrc_controller.h``, ``qmadrc_controller.c`` and ``replay.c``.

    Parameters
    ----------
    args : argparse.Namespace
        Reads ``scenario`` (a TOML file or None: the paper's experiment), ``preset``, ``set``
        (list of ``KEY=VALUE``), ``out`` and ``force``.

    Returns
    -------
    int
        0.

    Raises
    ------
    qmadrc.errors.ScenarioError, qmadrc.errors.ParameterError
        Bad input (the scenario, a ``--set``, ``--out``, a controller the module cannot carry);
        nothing is written; :func:`qmadrc.cli.main` returns 2.
    """
    from ..control import export_c

    scenario = load_scenario(args.scenario, args.preset, args.set)
    check_out(args.out, args.force)
    texts = export_c.sources(scenario)  # its refusals before anything is written
    with staged(args.out, args.force) as tmp:
        for name, text in texts.items():
            (tmp / name).write_text(text)
    print(f"wrote {args.out.rstrip('/')}/{', '.join(texts)} (controller {scenario.controller.kind}, "
          f"{scenario.controller.rate_hz:g} Hz); build: cc -std=c99 -O2 -o replay replay.c "
          f"qmadrc_controller.c -lm", file=sys.stderr, flush=True)
    return 0


def register(sub) -> None:
    """Add ``export-c`` to the CLI's subparsers action ``sub`` (once).

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The CLI's subparsers (as in :func:`qmadrc.cli.build_parser`).
    """
    if "export-c" in sub.choices:
        return
    from ..config.scenario import PRESETS

    e = sub.add_parser("export-c", help="write the scenario's controller as a dependency-free C99 module",
                       description="Write qmadrc_controller.h, qmadrc_controller.c (the controller's step "
                                   "function, observers and gains; double or float by -DQMADRC_FLOAT) and "
                                   "replay.c (replays a run's timeseries.csv) into --out. See docs/export.md.")
    e.add_argument("scenario", nargs="?", help="scenario TOML file (default: the paper's experiment)")
    e.add_argument("--preset", choices=sorted(PRESETS), help="a built-in scenario instead of a file")
    e.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="change one scenario key (a TOML value), e.g. --set controller.kind=pid; repeatable")
    e.add_argument("--out", required=True, metavar="DIR", help="output folder (written whole or not at all)")
    e.add_argument("--force", action="store_true", help="replace --out even if it holds files qmadrc did not write")
    e.set_defaults(func=cmd_export_c)
