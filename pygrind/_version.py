"""The version of pygrind (the package, its wheel and every run's summary.json)."""
__version__ = "0.1.0"
