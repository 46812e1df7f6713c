"""Headless batch evaluation (``abts-eval``): baselines, the avoidability oracle, metrics, FCD and plots.

The controllers it plays live in :mod:`abts.control`; :mod:`.runner` plays one
(case, policy) episode and schedules batches of them on worker processes (or Ray),
:mod:`.metrics` turns traces into rows and summaries, :mod:`.plots` draws them and
:mod:`.cli` is the command line.
"""
