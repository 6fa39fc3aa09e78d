"""Compatibility names for code written before the export/import split.

Export (spec -> URDF) is :mod:`modelgen.urdf_export`, import (URDF + sidecar -> spec) is
:mod:`modelgen.urdf_import`; new code imports from those modules.
"""

from __future__ import annotations

from modelgen.urdf_export import EXTENDED_BASE_JOINTS, export_urdf
from modelgen.urdf_import import spec_from_urdf_sidecar

__all__ = ["EXTENDED_BASE_JOINTS", "export_urdf", "spec_from_urdf_sidecar"]
