"""The package version, in a leaf module so that no module needs to import the package root.

The cache fingerprint of the package's source is in ``rlformulate.fingerprint``.
"""

from __future__ import annotations

__version__ = "0.1.0"
