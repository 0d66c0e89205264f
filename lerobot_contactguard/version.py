"""The package version, in a module of its own so that any layer can read it without importing the package's
``__init__`` (which registers lerobot types and imports the top layers)."""

__version__ = "0.1.0"
