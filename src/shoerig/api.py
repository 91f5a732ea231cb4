"""shoerig's Python API: the functions the command line calls, for notebooks and scripts.

>>> import shoerig
>>> ident = shoerig.identify("campaign")                    # doctest: +SKIP
>>> ident.to_pandas()                                      # doctest: +SKIP
>>> sim = shoerig.simulate("paper", shoe=ident)             # doctest: +SKIP
>>> sim.recommended_speed_kmh, sim.to_pandas()              # doctest: +SKIP

Every function takes paths or objects and returns a typed result
(:mod:`shoerig.results`); nothing is written unless a function says so
(:func:`run`, :func:`virtual_rig`, and the ``save`` helpers of :mod:`shoerig.io`).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from .errors import ShoerigInputError
from .results import Identification, MonteCarlo, Simulation
from .shoegear import Shoegear

__all__ = ["load_campaign", "load_scenario", "calibrate", "identify", "simulate", "monte_carlo", "run",
           "virtual_rig", "scenario_with_shoe"]


def load_campaign(campaign, *, calibrate_only: bool = False):
    """A validated :class:`~shoerig.campaign.Campaign` from its folder or ``campaign.toml`` (CONTRACT §1).

    ``calibrate_only`` accepts a campaign that holds only ``[camera]`` (before filming).
    """
    from .campaign import Campaign, load_campaign as _load

    return campaign if isinstance(campaign, Campaign) else _load(campaign, calibrate_only=calibrate_only)


def load_scenario(scenario):
    """A validated :class:`~shoerig.sim.scenario.Scenario` from a TOML path or a preset name (``"paper"``)."""
    from .sim.scenario import Scenario, load_scenario as _load

    return scenario if isinstance(scenario, Scenario) else _load(scenario)


def calibrate(campaign):
    """The camera calibration (:class:`~shoerig.vision.calibration.Calibration`) of a campaign
    (one that holds only ``[camera]`` will do)."""
    from .pipeline import calibrate_campaign

    return calibrate_campaign(load_campaign(campaign, calibrate_only=True))


def identify(campaign, *, progress: bool = False) -> Identification:
    """Calibrate, track every record and identify the shoegear (``shoerig identify``).

    Parameters
    ----------
    campaign : path or Campaign
        The campaign folder, its ``campaign.toml``, or a loaded campaign.
    progress : bool
        Progress bars while tracking.

    Returns
    -------
    Identification
        ``.data`` is ``identification.json``; ``.shoe()`` the identified
        shoegear; ``.to_pandas()`` one row per free-vibration record.
    """
    from .pipeline import identify_campaign

    return identify_campaign(load_campaign(campaign), progress=progress)


def scenario_with_shoe(scenario, shoe=None, *, model: str = "selected", record: int = 0, source: str | None = None):
    """The scenario with its ``[shoegear]`` replaced by an identified shoe.

    ``shoe`` may be an :class:`Identification` (its ``model``: ``"selected"``
    or ``"baseline"``), an ``identification.json`` path, an
    ``identification.json`` dict, a :class:`~shoerig.shoegear.Shoegear`, or
    None (the scenario's own shoe).
    """
    from .io import read_json
    from .sim.scenario import shoegear_from_identification

    scn = load_scenario(scenario)
    if shoe is None:
        return scn
    if isinstance(shoe, Shoegear):
        return replace(scn, shoe_model="lever").with_shoe(shoe, source or "a Shoegear given to simulate()")
    if isinstance(shoe, (str, Path)):
        source = source or str(shoe)
        shoe = read_json(shoe)
    data = shoe.to_json() if isinstance(shoe, Identification) else shoe
    src = source or "identification.json"
    spec = shoegear_from_identification(data, scn.shoe, model, record=record, source=src)
    label = "selected model" if model == "selected" else "baseline: linear viscous"
    return replace(scn, shoe_model="lever").with_shoe(spec, f"{src} ({label})")


def simulate(scenario, shoe=None, *, model: str = "selected", label: str = "", workers: int | None = None,
             progress: bool = False) -> Simulation:
    """Run the shoegear along the conductor rail at every speed of the scenario (``shoerig simulate``).

    Parameters
    ----------
    scenario : path, preset name or Scenario
    shoe : Identification, path, dict, Shoegear or None
        Replaces the scenario's ``[shoegear]`` (see :func:`scenario_with_shoe`).
    model : str
        With an identification: ``"selected"`` or ``"baseline"``.
    workers : int, optional
        Local processes (default: one per core).

    Returns
    -------
    Simulation
        ``.recommended_speed_kmh`` [km/h], ``.to_pandas()`` the sweep.
    """
    from .pipeline import simulate_scenario

    if workers is not None and workers < 1:
        raise ShoerigInputError("workers: at least 1")
    scn = scenario_with_shoe(scenario, shoe, model=model)
    return simulate_scenario(scn, label=label or scn.shoe_source, workers=workers, progress=progress)


def monte_carlo(scenario, identification: Identification, *, n: int = 16, seed: int = 0, workers=None,
                scheduler: str | None = None, progress: bool = False) -> MonteCarlo:
    """The speed limit's distribution over the identification's uncertainty (and the scenario's).

    ``scenario`` is run with the identified (selected) shoe; ``scheduler`` a
    Dask address (``tcp://host:port``) or None for local processes.
    """
    from .sim.montecarlo import monte_carlo as _mc, uncertain_parameters

    if n < 0:
        raise ShoerigInputError("n: the number of draws cannot be negative")
    scn = scenario_with_shoe(scenario, identification)
    params = uncertain_parameters(identification.to_json(), scn.shoe)
    data = _mc(scn, scn.shoe, params, n=n, seed=seed, workers=workers, scheduler=scheduler, progress=progress)
    return MonteCarlo(data)


def run(campaign, scenario, out, **options):
    """The whole chain into a folder, ending in ``report.html`` (``shoerig run``); see
    :func:`shoerig.workflow.run_campaign` for the options. Returns (report path, results)."""
    from .workflow import run_campaign

    return run_campaign(campaign, scenario, out, **options)


def virtual_rig(folder, *, preset: str = "paper", seed: int = 0, effects=None, overwrite: bool = False,
                progress: bool = False) -> dict:
    """Write a virtual campaign (``shoerig virtual-rig``); returns its truth (``truth.json``)."""
    from .rig.virtual import draw_config, make_campaign, preset as _preset

    cfg = draw_config(seed, list(effects)) if effects is not None else _preset(preset, seed)
    return make_campaign(cfg, folder, overwrite=overwrite, progress=progress)
