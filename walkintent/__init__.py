"""walkintent: early decoding of a smart-walker user's walking intention from RGB-D video."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("walkintent")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
