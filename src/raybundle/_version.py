"""The package version, written here once: pyproject.toml reads it, and so do ``raybundle.__version__`` and
``raybundle --version``."""

__version__ = "0.1.0"
