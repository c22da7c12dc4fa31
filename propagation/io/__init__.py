"""File input and output: atomic writes and the CCSDS Attitude Ephemeris Message.

:func:`atomic_path` and :func:`atomic_write` (:mod:`propagation.core.atomic`: a file is either
written whole or not at all) and ``read_aem``, ``write_aem``, ``AemError``
(:mod:`propagation.io.aem`) are importable from here.
"""

from __future__ import annotations

from attitude_lab.propagation.core.atomic import atomic_path, atomic_write
from attitude_lab.propagation.io.aem import AemError, read_aem, write_aem

__all__ = ["AemError", "atomic_path", "atomic_write", "read_aem", "write_aem"]
