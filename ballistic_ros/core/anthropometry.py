"""Segment mass fractions and COM locations of the 7-segment sagittal model.

Presets:
- ``de_leva_1996``: de Leva P. (1996) Adjustments to Zatsiorsky-Seluyanov's segment
  inertia parameters. J Biomech 29(9):1223-1230, Table 4 (male and female columns).
  Mass in % of body mass; COM in % of segment length from the proximal endpoint.
- ``study_table1``: the study's Table 1 (Zatsiorsky & Seluyanov 1983 regression for a
  1.75 m, 62 kg subject; ../shared/spec/paper.md): masses divided by 62 kg, COM
  distance divided by segment length (measured from the proximal end, as tabulated).
Segment lengths are not taken from the tables: they come from the markers.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

from .errors import ConfigError
from .records import SEGMENT_NAMES

# de Leva (1996) Table 4. (mass %, COM % from proximal endpoint, length mm).
# Head = VERT-CERV, trunk = CERV-MIDH, upper arm SJC-EJC, forearm EJC-WJC,
# hand WJC-MET3, thigh HJC-KJC, shank KJC-LMAL, foot HEEL-TTIP.
_DE_LEVA = {
    "male": {
        "head": (6.94, 59.76, 242.9), "trunk": (43.46, 44.86, 603.3),
        "upper_arm": (2.71, 57.72, 281.7), "forearm": (1.62, 45.74, 268.9),
        "hand": (0.61, 79.00, 86.2), "thigh": (14.16, 40.95, 422.2),
        "shank": (4.33, 44.59, 434.0), "foot": (1.37, 44.15, 258.1),
    },
    "female": {
        "head": (6.68, 58.94, 243.7), "trunk": (42.57, 41.51, 614.8),
        "upper_arm": (2.55, 57.54, 275.1), "forearm": (1.38, 45.59, 264.3),
        "hand": (0.56, 74.74, 78.0), "thigh": (14.78, 36.12, 368.5),
        "shank": (4.81, 44.16, 432.3), "foot": (1.29, 40.14, 228.3),
    },
}

# The study's Table 1: (length m, mass kg, COM m from the proximal end).
_STUDY_TABLE1 = {
    "hat": (0.61, 38.2, 0.35), "thigh": (0.36, 8.4, 0.13),
    "shank": (0.37, 2.6, 0.21), "foot": (0.09, 0.9, 0.04),
}
_STUDY_BODY_MASS_KG = 62.0

#: HAT COM fraction along mid-hip -> mid-shoulder used with de Leva. The derivation
#: (hat_com_fraction_de_leva) gives 0.614 with the shoulders at cervicale height; the
#: acromion line sits a little lower, and on the Vicon Plug-in Gait trials 0.60 matched
#: Vicon's CentreOfMass best (issue 2), so 0.60 is the default.
DE_LEVA_HAT_COM_FRACTION = 0.60


def hat_com_fraction_de_leva(sex: str = "male") -> float:
    """COM of head+trunk+both (hanging) arms as a fraction of mid-hip -> cervicale.

    Each part's COM height above mid-hip from de Leva's lengths and COM locations, with
    the shoulder joints at cervicale height and the arms hanging straight down."""
    t = _DE_LEVA[sex]
    trunk_len = t["trunk"][2]
    parts = []
    mass, com, length = t["trunk"]
    parts.append((mass, trunk_len * (1 - com / 100)))          # trunk COM, from CERV down
    mass, com, length = t["head"]
    parts.append((mass, trunk_len + length * (1 - com / 100)))  # head COM, above CERV
    down = 0.0
    for seg in ("upper_arm", "forearm", "hand"):
        mass, com, length = t[seg]
        parts.append((2 * mass, trunk_len - (down + length * com / 100)))
        down += length
    total = sum(m for m, _ in parts)
    return sum(m * h for m, h in parts) / total / trunk_len


@dataclass(frozen=True)
class SegmentTable:
    """Mass fraction (of body mass) and COM fraction (origin -> end) per segment."""
    name: str
    source: str
    mass_fraction: Mapping[str, float]
    com_fraction: Mapping[str, float]

    def masses(self, body_mass_kg: float) -> list[float]:
        """Segment masses (kg) in SEGMENT_NAMES order."""
        return [self.mass_fraction[s] * body_mass_kg for s in SEGMENT_NAMES]


def _per_side(values: Mapping[str, float]) -> dict[str, float]:
    out = {"hat": values["hat"]}
    for seg in ("thigh", "shank", "foot"):
        out[f"{seg}_l"] = values[seg]
        out[f"{seg}_r"] = values[seg]
    return out


def de_leva_1996(sex: str = "male") -> SegmentTable:
    """de Leva (1996) adjusted Zatsiorsky-Seluyanov parameters, HAT = head+trunk+arms."""
    if sex not in _DE_LEVA:
        raise ConfigError(f"anthropometry.sex: expected 'male' or 'female', got {sex!r}")
    t = _DE_LEVA[sex]
    hat_mass = t["head"][0] + t["trunk"][0] + 2 * (t["upper_arm"][0] + t["forearm"][0] + t["hand"][0])
    mass = {"hat": hat_mass / 100}
    com = {"hat": DE_LEVA_HAT_COM_FRACTION}
    for seg in ("thigh", "shank", "foot"):
        mass[seg] = t[seg][0] / 100
        com[seg] = t[seg][1] / 100
    return SegmentTable(f"de_leva_1996_{sex}", f"de Leva (1996) J Biomech 29:1223, Table 4 ({sex})",
                        _per_side(mass), _per_side(com))


def study_table1() -> SegmentTable:
    """The study's Table 1 (Zatsiorsky & Seluyanov 1983 for 1.75 m, 62 kg), as fractions."""
    mass = {s: m / _STUDY_BODY_MASS_KG for s, (_, m, _) in _STUDY_TABLE1.items()}
    com = {s: c / length for s, (length, _, c) in _STUDY_TABLE1.items()}
    return SegmentTable("study_table1", "paper.md Table 1 (Zatsiorsky & Seluyanov 1983)",
                        _per_side(mass), _per_side(com))


def make_table(name: str, sex: str = "male",
               mass_overrides: Mapping[str, float] | None = None,
               com_overrides: Mapping[str, float] | None = None) -> SegmentTable:
    """A preset by name, with optional per-segment overrides; fractions are validated."""
    if name == "de_leva_1996":
        table = de_leva_1996(sex)
    elif name == "study_table1":
        table = study_table1()
    else:
        raise ConfigError(f"anthropometry.table: expected 'de_leva_1996' or 'study_table1', got {name!r}")
    mass = dict(table.mass_fraction)
    com = dict(table.com_fraction)
    for label, over, target in (("mass_fraction", mass_overrides, mass), ("com_fraction", com_overrides, com)):
        for seg, value in (over or {}).items():
            if seg not in target:
                raise ConfigError(f"anthropometry.{label}.{seg}: unknown segment (expected one of {', '.join(SEGMENT_NAMES)})")
            target[seg] = float(value)
    for seg in SEGMENT_NAMES:
        if not 0 < mass[seg] < 1:
            raise ConfigError(f"anthropometry.mass_fraction.{seg}: expected a fraction in (0, 1), got {mass[seg]}")
        if not 0 <= com[seg] <= 1:
            raise ConfigError(f"anthropometry.com_fraction.{seg}: expected a fraction in [0, 1], got {com[seg]}")
    total = sum(mass.values())
    if abs(total - 1.0) > 0.01:
        raise ConfigError(f"anthropometry: segment mass fractions sum to {total:.4f}, expected 1 (±0.01)")
    source = table.source + (" with overrides" if (mass_overrides or com_overrides) else "")
    return SegmentTable(table.name, source, mass, com)
