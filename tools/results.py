#!/usr/bin/env python3
"""Regenerate abts's results: train, ship the policies, evaluate, write the report.

The pipeline is the package :mod:`abts.results`; ``--help`` lists its stages and options.
Nothing outside the work folder (``results/``) is written without ``--publish``.
"""

import sys

from abts.results.cli import get_options, main

if __name__ == "__main__":
    sys.exit(main(get_options()))
