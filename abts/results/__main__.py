"""``python -m abts.results``: the same as ``python tools/results.py``."""

import sys

from abts.results.cli import get_options, main

sys.exit(main(get_options()))
