"""logicflight: the command-line entry point over the project's packages."""

__version__ = "0.1.0"
