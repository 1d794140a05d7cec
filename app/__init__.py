"""The `magbench` command line and the technician GUI."""

__version__ = "0.1.0"
