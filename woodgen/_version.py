"""woodgen's version: one place (pyproject.toml reads it; spec hashes carry it)."""

__version__ = "0.4.0"
