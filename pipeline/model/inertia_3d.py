"""Segment inertial parameters of the 3-D lower-body model, as Plug-in Gait uses them
(METHODS §3.3, §17).

Plug-in Gait takes Dempster's (1955) masses and centres of mass as Winter (2009, Table 4.1)
tabulates them, so they come from :mod:`pipeline.model.anthropometry`'s ``"winter"`` table. Its
radius of gyration is Dempster's about the segment's *proximal* end, ρ_prox = √(ρ_cm² + c²)
(the parallel-axis theorem, c the COM fraction), applied about the COM and about the two axes
across the segment; the long axis has none. pyCGM2's ``Bsp`` (the CGM 1.0 parameters of
Vicon's model) holds the same numbers; Vicon's stored swing-phase moments, which are inertia
alone, agree with this choice and not with ρ_cm (tests/test_newton_euler_3d.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .anthropometry import segment_parameters

#: The leg segments of the 3-D model, distal to proximal, and the anthropometry table's name.
LEG_SEGMENTS_3D = {"foot": "foot", "tibia": "shank", "femur": "thigh"}


@dataclass(frozen=True)
class SegmentInertia3D:
    """One segment's inertial parameters as fractions (dimensionless).

    ``mass_fraction`` of the body mass; the COM at ``com_fraction`` of the way from the
    segment's proximal joint to its distal end (femur: hip → knee; tibia: knee → ankle; foot:
    ankle → toe, the 2nd metatarsal head); ``radii_of_gyration`` about axes through the COM
    parallel to the segment's x, y and z axes (:class:`~pipeline.model.segments.SegmentFrame`),
    as fractions of the proximal → distal length.
    """

    mass_fraction: float
    com_fraction: float
    radii_of_gyration: tuple[float, float, float]

    def inertia_kg_m2(self, body_mass_kg: float, length_m: float) -> np.ndarray:
        """The (3,) principal moments of inertia about the COM along the segment's x, y, z."""
        mass = self.mass_fraction * body_mass_kg
        return mass * (np.asarray(self.radii_of_gyration) * length_m) ** 2


def plug_in_gait_segments() -> dict[str, SegmentInertia3D]:
    """Plug-in Gait's foot, tibia and femur (Dempster 1955 via Winter 2009, Table 4.1).

    The two axes across each segment (x and y of the femur and tibia; for the foot, whose z
    runs along it, its x and y) take ρ_prox; the long axis 0.
    """
    fractions = segment_parameters(1.0, {"hat": 1.0, "thigh": 1.0, "shank": 1.0, "foot": 1.0})
    out = {}
    for name, table_name in LEG_SEGMENTS_3D.items():
        row = fractions[table_name]
        rho = float(np.hypot(row.radius_of_gyration_m, row.com_fraction))
        out[name] = SegmentInertia3D(row.mass_kg, row.com_fraction, (rho, rho, 0.0))
    return out
