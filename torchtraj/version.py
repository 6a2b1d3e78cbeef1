"""The version of torchtraj (a module of its own: provenance records import it without the package root)."""

__version__ = "0.1.0"
