"""tagloc: AMCL on a LiDAR map, corrected by fiducial markers on the ceiling.

``tagloc.Localizer`` (with ``LocalizerConfig`` and ``LaserSpec``) is the product; it is
imported on first use, so that ``import tagloc`` and ``tagloc --help`` stay quick.
"""

__version__ = "0.1.0"

_LAZY = ("Localizer", "LocalizerConfig", "LaserSpec")


def __getattr__(name):
    if name in _LAZY:
        from tagloc import localizer

        return getattr(localizer, name)
    raise AttributeError(f"module 'tagloc' has no attribute {name!r}")
