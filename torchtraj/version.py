"""The version of torchtraj, its one source (pyproject.toml reads it; a module of its own: provenance records
import it without the package root).  Bumped whenever a file format changes (CHANGELOG.md)."""

__version__ = "0.2.0"
