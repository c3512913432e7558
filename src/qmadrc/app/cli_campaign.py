"""``qmadrc campaign``: Monte Carlo, sensitivity and fault campaigns (:mod:`qmadrc.campaign`).

Bad input (the campaign file, ``--out``, an unreachable scheduler, a base scenario that is
refused) is refused before anything is written (exit 2); a base scenario that diverges, with
exit 3. The outputs appear whole at ``--out`` when the last member is done; until then
finished chunks are kept in ``<out>.partial``, which Ctrl-C leaves for ``--resume``.
"""

from __future__ import annotations

import sys

from ..errors import ScenarioError

__all__ = ["register", "cmd_campaign"]

# qmadrc.campaign.spec.PRESETS' names: not imported from there, since every command builds this
# parser and the campaign package takes a while to import (tests check the two agree).
PRESET_NAMES = ("payload_wind",)


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _pct(x: float) -> str:
    """A percentage with the digits that tell 99.96 % from 100 %."""
    return f"{100 * x:.2f}" if 0.0 < x < 0.001 or 0.999 < x < 1.0 else f"{100 * x:.1f}"


def _print(s: dict) -> None:
    lo, hi = s["pass_rate_wilson95"]
    print(f"campaign {s['campaign']!r}: {s['n']:,} members, {s['ran']:,} ran to the end, {s['passed']:,} pass "
          f"({_pct(s['pass_rate'])} %, Wilson 95 % [{_pct(lo)}, {_pct(hi)}] %)")
    if s["criteria"]:
        print("criteria: " + "; ".join(s["criteria"]))
    for why, d in s["failures"]["by_reason"].items():
        print(f"  failed, {why}: {d['count']:,} (members {', '.join(map(str, d['members'][:8]))}"
              f"{', ...' if d['count'] > 8 else ''})")
    names = [c.split(" ")[0] for c in s["criteria"] if c.split(" ")[0] in s["metrics"]]
    if names:
        print(f"{'metric':<28}{'p5':>11}{'p50':>11}{'p95':>11}{'max':>11}")
        for n in dict.fromkeys(names):
            m = s["metrics"].get(n)
            if m:
                print(f"{n:<28}" + "".join(f"{m[k]:>11.4g}" for k in ("p5", "p50", "p95", "max")))
    rq = s.get("requirements")
    if rq:
        worst = sorted(rq["violated_by"].items(), key=lambda kv: -kv[1])[:5]
        print("requirements most often violated: " + "; ".join(f"{k} ({v:,})" for k, v in worst if v) or
              "requirements: every one met by every member that ran")
    sens = s.get("sensitivity")
    if sens:
        if "skipped" in sens:
            print(f"sensitivity skipped: {sens['skipped']}")
        else:
            cols = list(next(iter(sens["indices"].values())))
            print(f"{sens['method']} sensitivity of {sens['metric']}:")
            print(f"  {'parameter':<32}" + "".join(f"{c:>13}" for c in cols))
            for k, v in sens["indices"].items():
                print(f"  {k:<32}" + "".join(f"{(x if x is not None else float('nan')):>13.4g}" for x in v.values()))
    print("worst: " + (", ".join(f"member {w['member']}" for w in s["worst"]) + " (scenario files in worst/)"
                       if s["worst"] else "none (no member ran: samples.csv gives each one's reason)"))
    resumed = f"; {s['resumed_members']:,} members were done before --resume" if s.get("resumed_members") else ""
    print(f"{s['steps']:,} closed-loop periods, {s['wall_time_s']:.1f} s in this run ({s['backend']}){resumed}")


def cmd_campaign(args) -> int:
    """``qmadrc campaign``: run a campaign file's members and write its report.

    ``--out`` gets :func:`qmadrc.campaign.report.write`'s files (figures unless
    ``--no-figures``), all at once when the last member is done; meanwhile finished chunks are
    kept in ``<out>.partial``, removed once ``--out`` is in place. The summary goes to stdout.

    Parameters
    ----------
    args : argparse.Namespace
        Reads ``file`` (a campaign TOML file) or ``preset`` (one of :data:`PRESET_NAMES`), one
        of the two; ``out``, ``force``, ``workers`` (int >= 1 or None: threads here, at most
        numba's thread count, or with ``--scheduler local`` Dask worker processes),
        ``scheduler`` (None, ``"local"`` or ``tcp://HOST:PORT``), ``resume`` (continue from
        ``<out>.partial``), ``chunk`` (int >= 1 or None: the file's ``campaign.chunk``),
        ``quiet`` and ``no_figures``.

    Returns
    -------
    int
        0 done; 130 Ctrl-C, 143 SIGTERM (returned here, not raised: ``--out`` is not written,
        the finished chunks stay in ``<out>.partial`` for ``--resume``, and the message says
        so).

    Raises
    ------
    qmadrc.errors.ScenarioError, qmadrc.errors.ParameterError
        Bad input (the campaign file, ``--preset`` with a file or neither, ``--out``,
        ``--workers``, ``--chunk``, the scheduler's address, a refused base scenario); nothing
        is written; :func:`qmadrc.cli.main` returns 2.
    qmadrc.errors.SimulationDiverged
        The base scenario itself diverges (no member is run); :func:`qmadrc.cli.main` returns 3.
    """
    from .. import _output
    from ..studies.campaign import Campaign, report, run

    from ..studies.campaign.execute import check_scheduler
    from ..studies.campaign.spec import preset_path

    if args.scheduler is not None:
        check_scheduler(args.scheduler)
    if not args.scheduler:  # the batch kernel calls engine.closed_loop (a cluster compiles on its workers)
        from .cli_shared import start_precompiling

        start_precompiling("all")
    if bool(args.file) == bool(args.preset):
        raise ScenarioError("give a campaign file or --preset, one of the two")
    c = Campaign.load(args.file or preset_path(args.preset))
    out = _output.check_out(args.out, args.force)
    if args.workers is not None and args.workers < 1:
        raise ScenarioError(f"--workers {args.workers}: must be at least 1")
    if args.chunk is not None and args.chunk < 1:
        raise ScenarioError(f"--chunk {args.chunk}: must be at least 1")
    if args.workers is not None and not args.scheduler:
        import numba

        if args.workers > numba.config.NUMBA_NUM_THREADS:
            raise ScenarioError(f"--workers {args.workers}: this machine runs at most "
                                f"{numba.config.NUMBA_NUM_THREADS} threads")
    n = c.samples
    if c.sensitivity is not None:
        d = c.dimension
        n = c.samples * (d + 2 if c.sensitivity.method == "sobol" else d + 1)
    _say(f"campaign {c.name!r}: {n:,} members of {c.base.simulation.duration:g} s"
         f"{' on ' + args.scheduler if args.scheduler else ''} ...")
    from .cli_shared import Terminated

    part = out.parent / f"{out.name}.partial"
    r = None
    try:
        r = run(c, out, workers=args.workers, scheduler=args.scheduler, resume=args.resume, chunk=args.chunk,
                quiet=args.quiet, keep=True)
        with _output.staged(args.out, args.force) as tmp:
            s = report.write(r, tmp, figures=not args.no_figures)
        r.partial.remove()  # the outputs are in place
    except (KeyboardInterrupt, Terminated) as e:
        # said here, whole: the program's own "nothing was written" would contradict the kept chunks
        how, code = ("terminated (SIGTERM)", 143) if isinstance(e, Terminated) else ("interrupted", 130)
        kept = len(list(part.glob("chunk_*.npz"))) if part.is_dir() else 0
        if kept:
            _say(f"qmadrc: {how}; {args.out!r} was not written; {kept} finished chunk(s) are kept in "
                 f"{_as_given(args.out, part)}: rerun with --resume to continue")
        else:
            _say(f"qmadrc: {how}; nothing was written")
        return code
    finally:
        if r is not None and r.partial is not None:
            r.partial.close()
    _print(s)
    _say(f"wrote {args.out}")
    return 0


def _as_given(given: str, path) -> str:
    """``path`` beside the user's ``--out``, spelt as they spelt it (relative stays relative)."""
    import os

    head, _ = os.path.split(given.rstrip("/" + os.sep))
    return os.path.join(head, path.name) if head else path.name


def register(sub) -> None:
    """Add ``campaign`` to the CLI's subparsers action ``sub`` (once).

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The CLI's subparsers, what ``parser.add_subparsers()`` returns (as in
        :func:`qmadrc.cli.build_parser`).
    """
    if "campaign" in sub.choices:
        return
    p = sub.add_parser("campaign", help="Monte Carlo, sensitivity and fault campaigns over many runs",
                       description="Run a campaign file (docs/campaigns.md): members drawn from its "
                                   "distributions, simulated in chunks here or on a Dask cluster.")
    p.add_argument("file", nargs="?", metavar="CAMPAIGN.toml")
    p.add_argument("--preset", choices=PRESET_NAMES, help="a shipped campaign instead of a file")
    p.add_argument("--out", required=True, help="output folder (replaced whole when the campaign is done)")
    p.add_argument("--workers", type=int, help="threads here (default: all cores), or Dask worker processes "
                                                "with --scheduler local")
    p.add_argument("--scheduler", metavar="ADDRESS|local",
                   help="run on Dask: 'local' for a LocalCluster here, or tcp://HOST:PORT (needs the dask extra)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted campaign from <out>.partial")
    p.add_argument("--chunk", type=int, help="members per chunk (default: the file's campaign.chunk)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--force", action="store_true", help="replace an --out folder that holds other files")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_campaign)
