"""Typed results passed between shoerig's steps (identify → simulate → Monte Carlo → report).

Each result holds what its step produced, in memory; ``to_json`` gives the
CONTRACT §3 file content and ``from_json`` reads it back, so a cached step
(``shoerig run`` reuses finished steps) yields the same object a fresh one
does. Files are written and read by :mod:`shoerig.io`, never here.

Units: the JSON content keeps the contract's names and units (``_mm``,
``_kmh`` where the key says so, SI otherwise); typed accessors return SI.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .shoegear import EFFECT_PARAMETER, Shoegear

__all__ = ["Provenance", "Identification", "Simulation", "MonteCarlo"]


@dataclass(frozen=True)
class Provenance:
    """What a campaign is: where its data came from.

    Attributes
    ----------
    kind : str
        ``"virtual"`` (made by a virtual rig, with known truth) or
        ``"measured"`` (anything else: a real rig, or a generator that does
        not say so).
    paper_rig : bool
        The campaign says it is the reference paper's rig (``[campaign]
        paper_rig = true``): only then are the paper's numbers compared.
    generator : dict
        For a virtual campaign: tool, configuration, seed, look (as the
        campaign's ``[campaign] generator`` states them); empty for a measured one.
    truth : dict or None
        A virtual campaign's ``truth.json`` content, if it ships one.
    """

    kind: str = "measured"
    paper_rig: bool = False
    generator: dict = field(default_factory=dict)
    truth: dict | None = None

    @property
    def description(self) -> str:
        """One sentence for the report [-]."""
        if self.kind == "virtual":
            g = self.generator
            bits = [f"configuration {g['config']!r}" if g.get("config") else None,
                    f"seed {g['seed']}" if g.get("seed") is not None else None,
                    f"look {g['look']!r}" if g.get("look") else None]
            what = ", ".join(b for b in bits if b)
            return (f"Synthetic campaign made by {g.get('tool', 'a virtual rig')}"
                    + (f" ({what})" if what else "") + ": the footage is rendered, the truth is known. "
                    "It checks the pipeline; it is not a measurement of a shoegear.")
        return "Measured campaign (the campaign does not say it was generated)."

    def to_json(self) -> dict:
        return {"kind": self.kind, "paper_rig": self.paper_rig, "generator": dict(self.generator),
                "description": self.description}

    @classmethod
    def from_json(cls, data: dict | None, truth: dict | None = None) -> "Provenance":
        data = data or {}
        return cls(data.get("kind", "measured"), bool(data.get("paper_rig", False)),
                   dict(data.get("generator") or {}), truth)


@dataclass
class Identification:
    """``shoerig identify``'s result: ``identification.json`` plus the camera and the tracks.

    Attributes
    ----------
    data : dict
        ``identification.json`` content (CONTRACT §3: ``static``,
        ``dynamic``, …, and ``provenance``).
    camera : dict
        ``camera.json`` content (calibration).
    tracks : dict
        File stem → track table (pandas DataFrame with CONTRACT §3's track
        columns plus ``u_px, v_px``) of every record; positions [mm].
    provenance : Provenance
    """

    data: dict
    camera: dict = field(default_factory=dict)
    tracks: dict = field(default_factory=dict)
    provenance: Provenance = field(default_factory=Provenance)

    # ---- typed accessors (SI)
    @property
    def static(self) -> dict:
        """The ``static`` section (contract names and units)."""
        return self.data["static"]

    @property
    def dynamic(self) -> list:
        """The ``dynamic`` records (contract names and units)."""
        return self.data.get("dynamic", [])

    @property
    def plate_stiffness(self) -> float:
        """Plate-equivalent stiffness ``k`` [N/m]."""
        return float(self.static["plate_stiffness_N_per_m"])

    @property
    def threshold_force(self) -> float:
        """Load at which the plate leaves the stop, friction taken out [N]."""
        return float(self.static["threshold_force_N"])

    @property
    def friction_force(self) -> float:
        """Half the static loading/unloading gap, at the plate [N]."""
        return float(self.static["friction_force_N"])

    def shoe(self, which: str = "selected", record: int = 0) -> Shoegear:
        """The identified :class:`~shoerig.shoegear.Shoegear` (``"selected"`` or ``"baseline"`` model).

        Stiffness, threshold and cubic term from the static section; mass and
        the dissipation/stop laws from the dynamic record's model.
        """
        st = self.static
        model = self.dynamic[record][which]
        base = Shoegear(equivalent_mass=float(self.dynamic[record]["equivalent_mass_kg"]),
                        stiffness=self.plate_stiffness, threshold_force=self.threshold_force,
                        cubic_stiffness=float(st.get("cubic_stiffness_N_per_m3", 0.0)))
        return Shoegear.from_dict(model["parameters"], base=base)

    def to_pandas(self):
        """One row per free-vibration record: frequency [Hz], decay [s], selected effects, gain."""
        import pandas as pd

        rows = [{"name": d["name"], "oscillation_frequency_Hz": d["oscillation_frequency_Hz"],
                 "natural_frequency_Hz": d["natural_frequency_Hz"], "decay_time_measured_s": d["decay_time_measured_s"],
                 "decay_time_baseline_s": d["baseline"]["decay_time_s"],
                 "decay_time_selected_s": d["selected"]["decay_time_s"],
                 "equivalent_mass_kg": d["equivalent_mass_kg"], "effects": ", ".join(d["selected"]["effects"]),
                 "rms_residual_baseline_mm": d["baseline"]["rms_residual_mm"],
                 "rms_residual_selected_mm": d["selected"]["rms_residual_mm"],
                 "rms_residual_ratio": d["gain"]["rms_residual_ratio"]} for d in self.dynamic]
        return pd.DataFrame(rows)

    def truth_table(self) -> list[dict]:
        """For a virtual campaign with its truth: each parameter, true and identified, and the error.

        Rows ``{"quantity", "unit", "truth", "identified", "error"}``; the
        error is relative [-] where the truth is non-zero, else absolute.
        Empty for a measured campaign.
        """
        tr = self.provenance.truth
        if not tr or not self.dynamic:
            return []
        st, d0 = self.static, self.dynamic[0]
        sg, tp = tr.get("shoegear", {}), tr.get("parameters", {})
        sel = d0["selected"]["parameters"]
        rows = [("plate stiffness", "N/m", sg.get("plate_stiffness_N_per_m"), st["plate_stiffness_N_per_m"]),
                ("threshold force", "N", sg.get("threshold_force_N"), st["threshold_force_N"]),
                ("equivalent mass", "kg", sg.get("equivalent_mass_kg"), d0["equivalent_mass_kg"])]
        tdyn = (tr.get("dynamic") or [{}])[0]
        rows += [("natural frequency", "Hz", tdyn.get("natural_frequency_Hz"), d0["natural_frequency_Hz"]),
                 ("decay time", "s", tdyn.get("decay_time_s"), d0["decay_time_s"])]
        effects = set(tr.get("effects", []))
        for eff, par in EFFECT_PARAMETER.items():  # each effect's fitted parameter, from the registry
            key = par.key
            if eff in effects or key in sel:
                ident = sel.get(key, st.get(key) if key == "cubic_stiffness_N_per_m3" else None)
                truth = tp.get(key) if eff in effects else 0.0
                rows.append((key, "", truth, ident))
        out = []
        for q, unit, t, i in rows:
            if t is None:
                continue
            err = None
            if i is not None:
                err = (i - t) / t if t else i - t
            out.append({"quantity": q, "unit": unit, "truth": t, "identified": i, "error": err,
                        "relative": bool(t)})
        return out

    def effects_table(self) -> list[dict]:
        """True and named effect sets per dynamic record (virtual campaign), empty otherwise."""
        tr = self.provenance.truth
        if not tr:
            return []
        true = sorted(tr.get("effects", []))
        return [{"record": d["name"], "true": true, "named": sorted(e for e in d["selected"]["effects"]),
                 "exact": sorted(d["selected"]["effects"]) == true} for d in self.dynamic]

    # ---- JSON
    def to_json(self) -> dict:
        """``identification.json`` content (with its ``provenance``)."""
        return {**self.data, "provenance": self.provenance.to_json()}

    @classmethod
    def from_json(cls, data: dict, *, camera: dict | None = None, tracks: dict | None = None,
                  truth: dict | None = None) -> "Identification":
        prov = Provenance.from_json(data.get("provenance"), truth)
        body = {k: v for k, v in data.items() if k != "provenance"}
        return cls(body, camera or {}, tracks or {}, prov)


@dataclass
class Simulation:
    """``shoerig simulate``'s result: the sweep, the verdict, the runs.

    Attributes
    ----------
    label : str
        Which shoe this is (for the report).
    data : dict
        ``simulation.json`` content: the scenario as run, the criterion,
        ``recommended_speed_kmh`` [km/h], ….
    sweep : pandas.DataFrame
        ``sweep.csv``: one row per speed (CONTRACT §3 columns) [N, s, m/s²].
    runs : dict
        Speed [km/h] → run table (``runs/<speed>.csv`` columns) as a
        DataFrame; may be empty when read back from a folder.
    """

    label: str
    data: dict
    sweep: object
    runs: dict = field(default_factory=dict)

    @property
    def recommended_speed_kmh(self):
        """The recommended speed [km/h], or None when no speed passes."""
        return self.data.get("recommended_speed_kmh")

    def to_pandas(self):
        """The sweep table (one row per speed)."""
        return self.sweep

    def to_json(self) -> dict:
        """``simulation.json`` content."""
        return self.data

    @classmethod
    def from_json(cls, data: dict, sweep, runs: dict | None = None, label: str = "") -> "Simulation":
        return cls(label, data, sweep, runs or {})


@dataclass
class MonteCarlo:
    """The speed limit's distribution over the uncertain inputs (``montecarlo.json``).

    Attributes
    ----------
    data : dict
        ``montecarlo.json`` content: draws, ``recommended_speed_kmh``
        [km/h], intervals, per-draw samples, sensitivities.
    """

    data: dict

    @property
    def recommended_speed_kmh(self):
        """Median recommended speed over the draws [km/h]."""
        return self.data.get("recommended_speed_kmh")

    def to_pandas(self):
        """One row per draw: the drawn inputs and its recommended speed [km/h]."""
        import pandas as pd

        rows = []
        for s in self.data.get("samples", []):
            row = {k: v for k, v in s.items() if not isinstance(v, (dict, list))}
            row.update({f"draw_{k}": v for k, v in (s.get("draw") or {}).items() if np.isscalar(v)})
            rows.append(row)
        return pd.DataFrame(rows)

    def to_json(self) -> dict:
        return self.data

    @classmethod
    def from_json(cls, data: dict) -> "MonteCarlo":
        return cls(data)
