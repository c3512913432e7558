"""The application: the ``qmadrc`` program, its commands, the web page and its start-up.

- :mod:`._program`: the program's entry (console script and ``python -m qmadrc``).
- :mod:`.cli`: the command line; :mod:`.cli_campaign`, :mod:`.cli_tools`, :mod:`.cli_web`,
  :mod:`.cli_export` its other commands, :mod:`.cli_shared` what they share.
- :mod:`.web`: ``qmadrc serve``, the interactive tuning page.
- Start-up: :mod:`._precompile` (compiling in a second process), :mod:`._figproc` (figures drawn
  by a forked process), :mod:`._gcpolicy` (the garbage-collection policy).
"""
