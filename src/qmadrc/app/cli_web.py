"""``qmadrc serve``: the interactive tuning page (:mod:`qmadrc.web`, the ``web`` extra).

``register(sub)`` adds the subcommand to the CLI's argparse subparsers, as ``cli_tools`` does.
Bad input (a scenario, the requirements, a port in use, the extra missing) raises
:class:`~qmadrc.errors.ScenarioError`, which ``cli.main`` turns into exit 2. The server runs
until Ctrl-C (exit 130) or SIGTERM (143); it writes no file.
"""

from __future__ import annotations

import ipaddress
import re
import socket
import sys

from ..errors import ScenarioError

__all__ = ["register", "cmd_serve"]


def _say(msg: str) -> None:  # as cli._say (not imported: cli imports this module)
    print(msg, file=sys.stderr, flush=True)


def _loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


LOCAL_NAMES = ("127.0.0.1", "localhost", "[::1]")
_NAME_RE = re.compile(r"(\*\.)?[a-z0-9]([a-z0-9-]*[a-z0-9])?(\.[a-z0-9]([a-z0-9-]*[a-z0-9])?)*")


def _host_name(name: str) -> str:
    """``--allow-host NAME`` as the Host-header pattern it allows (lower case, IPv6 in brackets)."""
    raw = name.strip().lower()
    bare = raw[1:-1] if raw.startswith("[") and raw.endswith("]") else raw
    try:
        ip = ipaddress.ip_address(bare)
    except ValueError:
        ip = None
    if ip is not None:
        return f"[{ip.compressed}]" if ip.version == 6 else ip.compressed
    if raw == "*" or not _NAME_RE.fullmatch(raw) or len(raw) > 253:
        raise ScenarioError(f"--allow-host {name!r}: must be a host name (box.lan), an IP address (192.168.1.5, "
                            f"[fe80::1]) or a domain wildcard (*.lan), without a port; '*' would accept any "
                            f"Host and turn the DNS-rebinding check off")
    return raw


def served_hosts(host: str, allow=()) -> list[str]:
    """The Host headers ``qmadrc serve --host HOST --allow-host ...`` accepts: the loopback names,
    the address listened on unless it is a wildcard (0.0.0.0, ::), and every ``--allow-host``.
    Any other Host is refused (400): a page of another site that resolves its own name to this
    machine (DNS rebinding) sends its own name.

    Parameters
    ----------
    host : str
        ``--host``, the address listened on (case and surrounding spaces ignored).
    allow : iterable of str, default ()
        The ``--allow-host`` names: host names, IP addresses (IPv6 with or without brackets)
        or domain wildcards ``*.lan``, without a port.

    Returns
    -------
    list of str
        The accepted Host names, lower case, IPv6 in brackets, each once: ``127.0.0.1``,
        ``localhost``, ``[::1]``, then the rest in the order given.

    Raises
    ------
    qmadrc.errors.ScenarioError
        ``host`` (unless a wildcard) or an ``allow`` name that is neither a host name, an IP
        address nor a domain wildcard (``*`` is refused), naming it.
    """
    out = list(LOCAL_NAMES)
    bound = host.strip().lower()
    if bound not in ("0.0.0.0", "::", "[::]", ""):
        out.append(_host_name(bound))
    for name in allow or ():
        out.append(_host_name(name))
    return list(dict.fromkeys(out))


def serving_urls(host: str, port: int, allow=()) -> list[str]:
    """The URLs ``qmadrc serve`` answers, the one to print first: the address listened on, or
    for a wildcard (0.0.0.0, ::, whose Host header is refused) http://localhost; then one per
    ``--allow-host`` name.

    Parameters
    ----------
    host : str
        ``--host``, the address listened on.
    port : int
        ``--port``.
    allow : iterable of str, default ()
        The ``--allow-host`` names (a ``*.domain`` wildcard gives no URL).

    Returns
    -------
    list of str
        ``http://NAME:PORT/`` URLs, each once.

    Raises
    ------
    qmadrc.errors.ScenarioError
        An ``--allow-host`` name :func:`served_hosts` refuses.
    """
    bound = host.strip().lower()
    bare = bound[1:-1] if bound.startswith("[") and bound.endswith("]") else bound  # "[::1]" as "::1"
    first = "localhost" if bare in ("0.0.0.0", "::", "") else (f"[{bare}]" if ":" in bare else bare)
    names = [first] + [h for h in (_host_name(n) for n in allow or ()) if not h.startswith("*.")]
    return [f"http://{n}:{port}/" for n in dict.fromkeys(names)]


def _check_port(host: str, port: int) -> None:
    if not 0 < port < 65536:
        raise ScenarioError(f"--port {port}: must be from 1 to 65535")
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as e:
            raise ScenarioError(f"cannot listen on {host}:{port}: {e.strerror or e} (another server there? "
                                f"try --port)") from None


def cmd_serve(args) -> int:
    """``qmadrc serve``: serve the interactive tuning page until stopped; writes no file.

    Runs the scenario once (compiling the kernel), then serves :func:`qmadrc.web.app.create_app`
    with uvicorn, accepting only the Host names of :func:`served_hosts`.

    Parameters
    ----------
    args : argparse.Namespace
        Reads ``scenario``, ``preset``, ``set`` (as ``simulate``), ``requirements`` (a
        requirements TOML file, a preset's name, or ``"none"``), ``host`` (str), ``port`` (int,
        1-65535) and ``allow_host`` (list of str).

    Returns
    -------
    int
        0 when the server stops of itself.

    Raises
    ------
    qmadrc.errors.ScenarioError, qmadrc.errors.ParameterError
        Bad input (the web extra missing, the scenario, the requirements, an ``--allow-host``
        name, a port out of range or in use); :func:`qmadrc.cli.main` returns 2.
    KeyboardInterrupt
        Ctrl-C or SIGTERM (``Terminated``): uvicorn shuts down and raises the signal again
        (uvicorn 0.58); :func:`qmadrc.cli.main` returns 130 (143).
    """
    from .web import missing_dependencies

    missing = missing_dependencies()
    if missing:
        raise ScenarioError(f"qmadrc serve needs the web extra ({', '.join(missing)} missing): "
                            f"pip install 'qmadrc[web]'")
    from .cli_shared import load_scenario
    from ..studies.requirements import Requirements

    scenario = load_scenario(args.scenario, args.preset, args.set)
    req = None if args.requirements == "none" else Requirements.load(args.requirements)
    hosts = served_hosts(args.host, args.allow_host)
    _check_port(args.host, args.port)
    if not _loopback(args.host):
        _say(f"qmadrc: warning: serving on {args.host}, not a loopback address: anyone who can reach this "
             f"machine can use the page (and its CPU)")
        if args.host in ("0.0.0.0", "::") and not args.allow_host:
            _say(f"qmadrc: only the Host names {', '.join(hosts)} are accepted: to open the page from another "
                 f"machine, give the name or address it uses with --allow-host NAME")
    import uvicorn

    from .web.app import create_app

    _say(f"compiling and running '{scenario.name}' once ...")
    app = create_app(scenario, req, hosts=hosts)
    from ._gcpolicy import settle

    settle()  # started: from here short collections, for the page's latency
    _say(f"serving {serving_urls(args.host, args.port, args.allow_host)[0]} (requirements: "
         f"{req.name if req else 'none'}); Ctrl-C stops")
    _say(f"accepted Host names: {', '.join(hosts)}; the page is also at "
         f"{', '.join(serving_urls(args.host, args.port, args.allow_host)[1:]) or 'no other address'}")
    config = uvicorn.Config(app, host=args.host, port=args.port, log_level="warning", access_log=False,
                            limit_concurrency=64, timeout_keep_alive=5, server_header=False)
    try:
        uvicorn.Server(config).run()
    finally:  # uvicorn re-raises the signal it stopped on: stop a running tune on that path too
        job = app.state.jobs["current"]
        if job is not None:
            job.stop()
    return 0


def register(sub) -> None:
    """Add ``serve`` to the CLI's subparsers action ``sub`` (once).

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The CLI's subparsers, what ``parser.add_subparsers()`` returns (as in
        :func:`qmadrc.cli.build_parser`).
    """
    if "serve" in sub.choices:
        return
    from ..config.scenario import PRESETS

    s = sub.add_parser("serve", help="a local web page: gains on sliders, responses redrawn live, tuning "
                                     "(needs the web extra)",
                       description="Serve the interactive tuning page on http://127.0.0.1:8050/ (see docs/web.md).")
    s.add_argument("scenario", nargs="?", metavar="SCN", help="scenario TOML file (default: the paper's experiment)")
    s.add_argument("--preset", choices=sorted(PRESETS), help="a built-in scenario instead of a file")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="change one scenario key (as for simulate); repeatable")
    s.add_argument("--requirements", default="paper", metavar="REQ",
                   help="requirements TOML file, or a preset: paper (default), strict; 'none' for no requirements")
    s.add_argument("--port", type=int, default=8050, help="TCP port (default 8050)")
    s.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this machine only)")
    s.add_argument("--allow-host", action="append", default=[], metavar="NAME",
                   help="a Host name (or address, or *.domain) the page may be opened by, besides localhost, "
                        "127.0.0.1, [::1] and the --host address; repeatable. Other Host headers get 400 "
                        "(guards against DNS rebinding)")
    s.set_defaults(func=cmd_serve)
