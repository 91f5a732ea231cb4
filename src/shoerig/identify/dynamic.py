"""Dynamic identification (compatibility): the names of the former single module.

The code lives by concern in :mod:`.signal` (change, frequency, decrement),
:mod:`.fitting` (output error, starts, bounds), :mod:`.selection` (search,
significance), :mod:`.diagnosis` (words) and :mod:`.records` (a campaign's
records together).
"""

from .diagnosis import diagnose
from .fitting import FailedFit, FitError, FitResult, fit_candidate, fit_trajectory, stiction_interval
from .records import DecayStiffness, published_model, stiffness_from_decays
from .selection import BIC_MARGIN, CANDIDATES, MIN_ENERGY_SHARE, DynamicResult, identify_dynamic
from .signal import decrement_analysis, extrema, locate_change, ljung_box, noise_level, oscillation_frequency

__all__ = ["FitResult", "FitError", "FailedFit", "DynamicResult", "locate_change", "oscillation_frequency", "extrema",
           "decrement_analysis", "fit_candidate", "identify_dynamic", "stiffness_from_decays", "DecayStiffness",
           "CANDIDATES", "BIC_MARGIN", "MIN_ENERGY_SHARE", "noise_level", "ljung_box", "published_model",
           "fit_trajectory", "stiction_interval", "diagnose"]
