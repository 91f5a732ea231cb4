"""shoerig: camera-based identification of third-rail shoegear, and the speed it allows.

The Python API (:mod:`shoerig.api`) is available from the package itself,
imported on first use so that ``import shoerig`` stays light::

    import shoerig
    ident = shoerig.identify("path/to/campaign")   # -> shoerig.results.Identification
    sim = shoerig.simulate("paper", shoe=ident)     # -> shoerig.results.Simulation
"""

__version__ = "0.1.0"

_API = ("load_campaign", "load_scenario", "calibrate", "identify", "simulate", "monte_carlo", "run",
        "virtual_rig", "scenario_with_shoe")
_RESULTS = ("Identification", "Simulation", "MonteCarlo", "Provenance")

__all__ = ["__version__", *_API, *_RESULTS, "Shoegear"]


def __getattr__(name):
    if name in _API:
        from . import api

        return getattr(api, name)
    if name in _RESULTS:
        from . import results

        return getattr(results, name)
    if name == "Shoegear":
        from .shoegear import Shoegear

        return Shoegear
    raise AttributeError(f"module 'shoerig' has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
