"""The ``acq`` command line: thin commands that parse, call one library function, and map
domain errors to exit codes."""
