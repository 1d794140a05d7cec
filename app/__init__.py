"""The `magbench` command line and the technician GUI."""

from procedures.version import software_version

__version__ = software_version()  # one source: the package's metadata
