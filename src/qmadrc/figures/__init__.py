"""Figures: matplotlib figures of runs (never pyplot), in one shared style.

- :mod:`.figstyle`: the shared style, the Agg-canvas figure, curves, axes placement, captions.
- :mod:`.plots`: the paper's figures (Figs. 2 and 5-17).
- :mod:`.plots_arm`, :mod:`.plots_mission`, :mod:`.plots_analysis`: a moving arm's run, a
  flight path, the frequency analysis.
- :mod:`.compare`: several run directories side by side, figures and one metrics table.
- :mod:`.animate`: an animation of a logged run.
"""
