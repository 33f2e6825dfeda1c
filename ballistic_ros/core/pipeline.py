"""The whole chain in one streaming object: markers + loads -> segments, COM, events, steps.

It composes exactly the stage objects the four nodes run (SegmentModel, ComEstimator,
the gait-event stage, StepChecker), so the offline converter and the live nodes compute
the same numbers by construction.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Union

import numpy as np

from .com import ComEstimator, StanceTracker
from .config import Config
from .gait_events import GaitEventStage
from .records import ComSample, GaitEvent, QualityIssue, SegmentFrame, Step
from .segments import SegmentModel
from .steps import StepChecker

Record = Union[SegmentFrame, ComSample, GaitEvent, Step, QualityIssue]


@dataclass(frozen=True)
class LabeledCom:
    """A COM sample with the display stance and along-progression values (com.csv)."""
    sample: ComSample
    stance: str | None
    com_x: float
    com_xdot: float


def make_event_stage(cfg: Config) -> GaitEventStage:
    """The gait-event stage (load, kinematic, reference or auto, per events.source)."""
    return GaitEventStage(cfg)


class Pipeline:
    """Feed marker frames and load samples in any interleaving (each stream in stamp
    order); every call returns the records that became final."""

    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg
        self.segments = SegmentModel(cfg)
        self.com = ComEstimator(cfg)
        self.events = make_event_stage(cfg)
        self.checker = StepChecker(cfg)
        self.stance = StanceTracker(cfg)
        self.reference_events: list[GaitEvent] = []

    def add_markers(self, stamp_ns: int, xyz: np.ndarray) -> list[Record]:
        frame, issues = self.segments.frame(stamp_ns, xyz)
        out: list[Record] = [frame, *issues]
        events, issues = self.events.add_landmarks(frame.stamp_ns, frame.joints)
        out += issues
        out += self._events(events)
        samples, issues = self.com.add(frame)
        out += issues
        return out + self._com(samples)

    def add_load(self, topic: str, stamp_ns: int, fz: float) -> list[Record]:
        events, issues = self.events.add_load(topic, stamp_ns, fz)
        return [*issues, *self._events(events)]

    def add_reference_event(self, event: GaitEvent) -> list[Record]:
        """Annotated events: recorded here; they drive steps only with events.source = reference."""
        self.reference_events.append(event)
        events, issues = self.events.add_reference(event)
        return [*issues, *self._events(events)]

    def flush(self) -> list[Record]:
        out: list[Record] = []
        events, issues = self.events.flush()
        out += [*issues, *self._events(events)]
        samples, issues = self.com.flush()
        out += issues + self._com(samples)
        steps, issues = self.checker.flush()
        return out + [*steps, *issues]

    def _com(self, samples: list[ComSample]) -> list[Record]:
        out: list[Record] = []
        for s in samples:
            out.append(s)
            steps, issues = self.checker.add_com(s)
            out += [*steps, *issues]
        return out

    def _events(self, events: list[GaitEvent]) -> list[Record]:
        out: list[Record] = []
        for e in events:
            out.append(e)
            self.stance.add_event(e)
            steps, issues = self.checker.add_event(e)
            out += [*steps, *issues]
        return out

    def label(self, s: ComSample) -> LabeledCom:
        """Stance and along-progression display values for a COM sample."""
        return LabeledCom(s, *self.stance.label(s))


@dataclass
class PipelineResult:
    """Everything a run produced, by kind, in emission order."""
    segments: list[SegmentFrame] = field(default_factory=list)
    com: list[ComSample] = field(default_factory=list)
    events: list[GaitEvent] = field(default_factory=list)
    steps: list[Step] = field(default_factory=list)
    issues: list[QualityIssue] = field(default_factory=list)

    def add(self, records: Iterable[Record]) -> None:
        for r in records:
            if isinstance(r, SegmentFrame):
                self.segments.append(r)
            elif isinstance(r, ComSample):
                self.com.append(r)
            elif isinstance(r, GaitEvent):
                self.events.append(r)
            elif isinstance(r, Step):
                self.steps.append(r)
            else:
                self.issues.append(r)


def run_pipeline(cfg: Config, marker_stamps_ns: np.ndarray, markers: np.ndarray,
                 loads: Iterable[tuple[str, int, float]] = (),
                 reference_events: Iterable[GaitEvent] = ()) -> PipelineResult:
    """Drive a Pipeline over whole arrays, interleaving the streams by stamp (markers
    first at equal stamps). Convenience for tests and batch use; same code path."""
    pipe = Pipeline(cfg)
    result = PipelineResult()
    load_list = sorted(loads, key=lambda t: t[1])
    refs = sorted(reference_events, key=lambda e: e.stamp_ns)
    li = ri = 0
    for stamp, xyz in zip(np.asarray(marker_stamps_ns, dtype=np.int64), markers):
        while li < len(load_list) and load_list[li][1] < stamp:
            result.add(pipe.add_load(*load_list[li]))
            li += 1
        while ri < len(refs) and refs[ri].stamp_ns < stamp:
            result.add(pipe.add_reference_event(refs[ri]))
            ri += 1
        result.add(pipe.add_markers(int(stamp), xyz))
    for item in load_list[li:]:
        result.add(pipe.add_load(*item))
    for ev in refs[ri:]:
        result.add(pipe.add_reference_event(ev))
    result.add(pipe.flush())
    return result
