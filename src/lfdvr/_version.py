"""The package's version: written once, in pyproject.toml; an installed package's metadata
carries it."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("lfdvr")
except PackageNotFoundError:  # the sources on sys.path without an install
    __version__ = "0+unknown"
