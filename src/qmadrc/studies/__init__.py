"""Studies: what is asked of many runs.

- :mod:`.requirements`: design requirements (Simulink Design Optimization semantics).
- :mod:`.tuning`: response optimisation of the gains against requirements.
- :mod:`.analysis`: frequency-domain analysis of the loops as implemented.
- :mod:`.campaign`: Monte Carlo, sensitivity and fault campaigns.
- :mod:`.landing`: the paper's landing point, open-loop drop against closed-loop landings.
- :mod:`.validation`: cross-checks against peers (the rigid-body plant against RotorPy).
"""
