"""palpate: find hard objects hidden in soft material by touch, and map their shape.

The method is `palpate.explore`, the MuJoCo testbed `palpate.sim`, the live rig
`palpate.hardware`; this package holds only the version and the command line that composes them.
"""

from pkgutil import extend_path

# The editable install (setup.cfg: strict mode) puts a link tree of the package on sys.path. When
# the repository root is on sys.path too (python -m, pytest), this folder is found first and
# would hide the link tree's palpate.explore, palpate.sim and palpate.hardware: take every
# palpate/ folder on sys.path as part of the package, as pkgutil-style packages do.
__path__ = extend_path(__path__, __name__)

__version__ = "0.1.0"

__all__ = ["__version__"]
