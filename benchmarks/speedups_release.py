"""The start-up tricks of release afdf3be one at a time: ``qmadrc`` with some of them off.

    python benchmarks/speedups_release.py TRICKS qmadrc-arguments...

run with the release installed (``pip install .`` of commit afdf3be in a new virtual
environment); TRICKS is a comma list of those to switch off, or ``none``: ``precompile`` (the
compiling process of a cold cache), ``figproc`` (the figure process forked before the run),
``prepare`` (its frames and Fig. 2 built ahead at the idle priority), ``workers`` (the figure
processes ``plots.paper_figures`` forks), ``csvfork`` (the CSV formatted in forked processes,
``--no-figures`` only), ``gc`` (the program's collector policy). The release had no switch: this
patches it from outside. docs/performance.md has what it measured; ``benchmarks/run.py
--speedups`` measures today's switch (``QMADRC_SPEEDUPS``) side by side with the release.
"""

import sys

off = set(sys.argv[1].split(",")) - {"none", ""}
sys.argv = ["qmadrc"] + sys.argv[2:]
if "precompile" in off:
    from qmadrc import _precompile

    _precompile.needed = lambda: False
if "figproc" in off:
    from qmadrc import _figproc

    def _no_process(self, *args, **kw):
        self._pid = self._go = self._file = self._job = None  # wait() then draws in this process

    _figproc.FigureProcess.__init__ = _no_process
if "prepare" in off:
    from qmadrc import _figproc

    _init = _figproc.FigureProcess.__init__
    _figproc.FigureProcess.__init__ = lambda self, scenario=None, prepare=True, busy=False: _init(
        self, scenario, False, busy)
if "workers" in off:
    from qmadrc import plots

    plots._worker_count = lambda workers: 1
if "csvfork" in off:
    from qmadrc import result

    result._processes = lambda n: 1
if "gc" in off:
    from qmadrc import cli

    sys.exit(cli.console())
from qmadrc._program import main

sys.exit(main())
