"""aermani: learn the residual dynamics of aerial manipulators and fly with what was learned.

Importing the package is cheap: no torch, pybullet or Lightning import happens here.
"""

__version__ = "0.1.0"
