"""The reference paper's numbers, in one place (``../shared/paper/REFERENCE_VALUES.md``).

Everything that compares with the paper, or that was built from it (the
virtual rig's ``paper`` preset, the paper scenario), reads these. The report
shows them only for a campaign that says it is the paper's rig
(``[campaign] paper_rig = true``).

Units: as the names say (SI unless ``_mm``, ``_kmh``).
"""

from __future__ import annotations

#: §5 rig measurements
PIVOT_TO_PLATE_MM = 428.0
PIVOT_TO_SPRING_MM = 65.0
WEIGHED_MASS_KG = 8.914                     # plate + bracket + insulation plate
THRESHOLD_FORCE_N = 120.0                   # load at which the plate begins to move
DEFLECTION_MEASURED_MM = {130.0: 39.0, 140.0: 75.0}
PERIODS_S = (0.474, 0.470, 0.472)           # first three periods after 140 N -> 130 N
DECAY_TIME_S = 2.7                          # until the amplitude stays below 1 mm
#: §5 published (FEM) shoegear model
SPRING_STIFFNESS_N_PER_M = 11300.0
ROTATIONAL_DAMPING_N_M_S_PER_RAD = 0.5
PUBLISHED_PERIOD_S = 0.4575                 # the published model's simulated period
PUBLISHED_DECAY_TIME_S = 2.54
#: Table 2: load [N] -> (simulated deflection [mm], difference from the test [mm])
TABLE2_SIMULATED = {130.0: (38.4, 0.6), 135.0: (57.6, 4.6), 140.0: (76.9, 1.9), 120.0: (0.0, 0.0)}
#: §8 speed sweep (Figs. 25-29)
SWEEP = {
    "contact_force_mean_N": "about 134 N, rising with speed",
    "contact_force_std_N": "grows sharply from 120 km/h, 117 N at 140 km/h",
    "loss_of_contact_count": {"120": 1, "140": 9},
    "plate_acceleration_max_m_s2": "approaches 200 m/s² at 140 km/h, about twice the 120 km/h value",
    "rail_acceleration_max_m_s2": "at 140 km/h about twice that at 120 km/h",
    "recommended_speed_kmh": 120,
}
#: the sweep's numbers as points for the figures: (speed [km/h], value)
SWEEP_POINTS = {"std": [(140, 117.0)], "loss": [(120, 1), (140, 9)], "plate": [(140, 200.0)]}
