"""Sub-commands of the ``sphooc`` command line, one module each."""
