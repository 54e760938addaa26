"""``python -m sphooc``: the command line."""

from sphooc.analysis.cli import console_main

console_main()
