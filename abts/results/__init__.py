"""The results pipeline behind ``tools/results.py``: train the grid, ship, evaluate, report.

One module per stage of the data flow:

- :mod:`.runs`: the training grid (scenario × preset × seed), each run's state
  (new, partial, done) and ``abts-train`` to start or resume the unfinished ones;
- :mod:`.shipping`: each scenario's candidates, their validation and the shipped policy;
- :mod:`.evaluation`: ``abts-eval`` on the held-out cases, the speed × distance grid, the
  Figure-4 episode and the road frictions;
- :mod:`.report` with :mod:`.figures`: ``results.md`` from ``templates/`` and the figures;
- :mod:`.folders`: where each of them reads and writes;
- :mod:`.cli`: the command line, ``get_options`` and ``main``.

The quality bar and the shipping rule are :mod:`abts.results.bar`'s.  Nothing is
written outside the work folder unless ``--publish`` is given.
"""
