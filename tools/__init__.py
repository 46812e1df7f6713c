"""Command-line scripts of the project (run as ``python tools/NAME.py``); a package so tests import them."""
