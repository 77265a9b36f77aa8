"""The ``dad3d`` command line."""
