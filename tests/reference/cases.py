"""Inputs shared by several tests."""

from __future__ import annotations

import numpy as np

from solver.excitation import Excitation
from solver.simulate import cosine_trough

#: speed (m/s) and distance (m) of the run over :func:`contact_loss_and_saturation_excitation`
#: (900 steps of 1e-4 s)
SATURATION_SPEED_M_S = 100 / 3.6
SATURATION_DISTANCE_M = 2.5


def contact_loss_and_saturation_excitation() -> Excitation:
    """A 1 m, 4.5 mm vertical dip at x = 1 m and a 1 m, 5 mm lateral kink of both rails at
    x = 1.5 m on a 0.05 m grid from x = 0 (profiles applied to the rails as they are): at
    100 km/h the front wheelset, starting at x = 0, leaves the rail in the dip and its creep
    force reaches the friction limit in the kink (about 160 and 200 of the 7 200 wheel-steps
    of the 2.5 m run, ``SimulationResult.contact_counts``)."""
    dx = 0.05
    x = np.arange(0.0, 3.0 + dx / 2, dx)
    z = cosine_trough(1.0, 0.0045, centre_m=1.0)(x)
    y = cosine_trough(1.0, 0.005, centre_m=1.5)(x)
    zeros = np.zeros_like(x)
    return Excitation(0.0, dx, z, z.copy(), y, y.copy(), zeros, zeros.copy())
