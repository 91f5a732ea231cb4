"""Dynamic identification (compatibility): the names of the former single module.

The code lives by concern in :mod:`.signal` (change, frequency, decrement),
:mod:`.fitting` (output error, starts, bounds), :mod:`.selection` (search,
choice), :mod:`.significance` (error model, thresholds), :mod:`.diagnosis` (words) and :mod:`.records` (a campaign's
records together).
"""

from .diagnosis import diagnose
from .fitting import FailedFit, FitError, FitResult, fit_candidate, fit_trajectory, stiction_interval
from .records import DecayStiffness, published_model, stiffness_from_decays
from .selection import (BIC_MARGIN, DynamicResult, NotFitted, RecordFits, Selection, effect_sets, fit_record,
                        identify_dynamic, record_result, select)
from .significance import PRACTICAL, ErrorModel
from .signal import decrement_analysis, extrema, locate_change, ljung_box, noise_level, oscillation_frequency

__all__ = ["FitResult", "FitError", "FailedFit", "DynamicResult", "locate_change", "oscillation_frequency", "extrema",
           "decrement_analysis", "fit_candidate", "identify_dynamic", "stiffness_from_decays", "DecayStiffness",
           "BIC_MARGIN", "PRACTICAL", "ErrorModel", "effect_sets", "fit_record", "select",
           "record_result", "RecordFits", "Selection", "NotFitted", "noise_level", "ljung_box", "published_model",
           "fit_trajectory", "stiction_interval", "diagnose"]
