"""Why a run found no step: what the stages saw, summed up in one warning at the end of the input.

A conversion that ends with 0 steps and no reason is indistinguishable from a recording without walking.
:class:`NoStepReport` watches the COM samples and gait events the Pipeline passes between its stages and,
at ``Pipeline.flush()`` when no step was made, names the first stage that came up empty, with counts:
no COM sample, no load sample, no load above the contact threshold (with each foot's peak load), no heel
contact, no toe-off, no double support before any toe-off (the checker's rule: the other foot's heel
contact before the toe-off, that foot not lifted since), or the COM invalid during every double support
(else: the checker's own warnings say why). It is a QualityIssue of node ``checker`` with key
``no_steps`` (the converter prints it in its summary; see convert.py).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

from .config import Config
from .records import ComSample, Foot, GaitEvent, QualityIssue, other_foot

#: QualityIssue.key of the note (convert.py's NO_STEPS_KEY).
KEY = "no_steps"
NODE = "checker"


class NoStepReport:
    """Counts of what reached the checker, and the note for a run without steps."""

    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg
        self.com_total = 0
        self.com_invalid = 0
        self._invalid_runs: list[list[int]] = []   # [first, last] stamps of runs of invalid COM samples
        self._in_invalid = False
        self.heel_contacts = 0
        self.toe_offs = 0
        self._heel: dict[str, int | None] = {"left": None, "right": None}
        self._toe: dict[str, int | None] = {"left": None, "right": None}
        self.double_supports: list[tuple[int, int]] = []   # (heel contact, toe-off) of observed ones
        self.newest_ns = 0

    def com(self, samples: Sequence[ComSample]) -> None:
        """COM samples as the checker gets them (an invalid one is all NaN)."""
        for s in samples:
            self.com_total += 1
            x = s.lab[0]
            if x != x:
                self.com_invalid += 1
                if self._in_invalid:
                    self._invalid_runs[-1][1] = s.stamp_ns
                else:
                    self._invalid_runs.append([s.stamp_ns, s.stamp_ns])
                    self._in_invalid = True
            else:
                self._in_invalid = False
        if samples and samples[-1].stamp_ns > self.newest_ns:
            self.newest_ns = samples[-1].stamp_ns

    def event(self, e: GaitEvent) -> None:
        """A gait event as the checker gets it: counted, double supports found by the checker's rule."""
        if e.stamp_ns > self.newest_ns:
            self.newest_ns = e.stamp_ns
        if e.kind == "heel_contact":
            self.heel_contacts += 1
            self._heel[e.foot] = e.stamp_ns
            return
        self.toe_offs += 1
        stance = other_foot(e.foot)
        h, lifted = self._heel[stance], self._toe[stance]
        since = getattr(e, "stance_loaded_from_ns", None)   # the stance foot loaded since its record began
        if h is not None and h < e.stamp_ns and (lifted is None or lifted <= h):
            self.double_supports.append((h, e.stamp_ns))
        elif since is not None and since < e.stamp_ns and (h is None or h < since) \
                and (lifted is None or lifted < since):
            self.double_supports.append((since, e.stamp_ns))
        self._toe[e.foot] = e.stamp_ns

    def _com_invalid_in(self, a: int, b: int) -> bool:
        """Whether an invalid COM sample lies in [a, b]."""
        runs = self._invalid_runs
        i = _first_ending_at_or_after(runs, a)
        return i < len(runs) and runs[i][0] <= b

    def note(self, steps: int, source: str, loads_seen: bool, load_peaks: Mapping[Foot, float | None],
             on_n: float) -> QualityIssue | None:
        """The warning for a run that made no step (None when it made some)."""
        if steps:
            return None
        cause = self._cause(source, loads_seen, load_peaks, on_n)
        valid = self.com_total - self.com_invalid
        message = (f"0 steps: {cause} ({self.toe_offs} toe-offs, {self.heel_contacts} heel contacts, "
                   f"{len(self.double_supports)} with a double support, {valid} of {self.com_total} COM "
                   f"samples valid)")
        return QualityIssue(self.newest_ns, NODE, "WARN", message, KEY,
                            {"toe_offs": str(self.toe_offs), "heel_contacts": str(self.heel_contacts),
                             "double_supports": str(len(self.double_supports)),
                             "com_valid": str(valid), "com_samples": str(self.com_total)})

    def _cause(self, source: str, loads_seen: bool, load_peaks: Mapping[Foot, float | None], on_n: float) -> str:
        """The first stage that came up empty, in one clause."""
        if self.com_total == 0:
            return "no COM sample (no marker frames, or too few to detect their rate)"
        if self.toe_offs + self.heel_contacts == 0:
            if source == "reference":
                return "no reference gait event (events.source reference)"
            if source == "kinematic":
                return "no gait event detected from the marker landmarks (events.source kinematic)"
            if not loads_seen:
                topics = ", ".join(list(self.cfg.topics["load_left"]) + list(self.cfg.topics["load_right"]))
                return f"no load sample on the load topics ({topics})"
            peaks = ", ".join(f"{foot} {'none' if p is None else f'{p:.4g} N'}" for foot, p in load_peaks.items())
            if all(p is None or p <= on_n for p in load_peaks.values()):
                return (f"no foot load rose above the contact threshold (events.on_fraction x body weight = "
                        f"{on_n:.4g} N; highest usable load per foot: {peaks})")
            return (f"no heel contact or toe-off detected from the loads: no foot was loaded above the contact "
                    f"threshold ({on_n:.4g} N) and unloaded again for the minimum durations (highest usable load "
                    f"per foot: {peaks}; see the load warnings)")
        if self.heel_contacts == 0:
            return "no heel contact detected"
        if self.toe_offs == 0:
            return "no toe-off detected"
        if not self.double_supports:
            return "no double support observed (no toe-off came after a heel contact of the other foot)"
        invalid = sum(1 for h, t in self.double_supports if self._com_invalid_in(h, t))
        if invalid == len(self.double_supports):
            return "the COM was invalid during every double support (markers missing or implausible)"
        return (f"the checker gave no verdict at any toe-off with a double support ({invalid} with an invalid "
                f"COM; see its warnings)")


def _first_ending_at_or_after(runs: list[list[int]], a: int) -> int:
    """Index of the first run whose last stamp is >= a (runs are in stamp order)."""
    lo, hi = 0, len(runs)
    while lo < hi:
        mid = (lo + hi) // 2
        if runs[mid][1] < a:
            lo = mid + 1
        else:
            hi = mid
    return lo
