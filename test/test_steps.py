"""StepChecker against closed-form pendulum states (no markers, no filter)."""
from __future__ import annotations

import numpy as np
import pytest

from ballistic_ros.core import pendulum
from ballistic_ros.core.config import load_config
from ballistic_ros.core.records import NS_PER_S, ComSample, GaitEvent
from ballistic_ros.core.steps import StepChecker

FS = 100.0
HEIGHT = 0.9  # m, COM height above the stance ankle (constant: a true LIPM)


def _cfg(**kw: object):
    return load_config(overrides={"body_mass_kg": 70.0, "height_m": 1.75, **kw})


def _samples(t: np.ndarray, x: np.ndarray, xdot: np.ndarray, stance: str, axis: np.ndarray) -> list[ComSample]:
    """ComSamples whose COM relative to the stance ankle is (x along axis, 0, HEIGHT)."""
    out = []
    for ti, xi, vi in zip(t, x, xdot):
        rel = np.array([xi * axis[0], xi * axis[1], HEIGHT])
        vel = np.array([vi * axis[0], vi * axis[1], 0.0])
        far = np.full(3, 5.0)  # the other ankle: irrelevant
        rl, vl, rr, vr = (rel, vel, far, vel) if stance == "left" else (far, vel, rel, vel)
        out.append(ComSample(int(round(ti * NS_PER_S)), rel + 1.0, vel, rl, vl, rr, vr))
    return out


def _run(checker: StepChecker, samples: list[ComSample], events: list[GaitEvent]):
    steps, issues = [], []
    for e in events:  # events first: the step waits for COM after its toe-off
        s, i = checker.add_event(e)
        steps += s
        issues += i
    for c in samples:
        s, i = checker.add_com(c)
        steps += s
        issues += i
    return steps, issues


@pytest.mark.parametrize("energy", [-0.05, 0.0, 0.15])
@pytest.mark.parametrize("axis_name, axis", [("+x", (1, 0)), ("-x", (-1, 0)), ("+y", (0, 1)), ("-y", (0, -1))])
def test_step_values_match_the_closed_form(energy: float, axis_name: str, axis: tuple[int, int]) -> None:
    omega0 = float(pendulum.natural_frequency(HEIGHT))
    x_to = -0.12
    xdot_to = float(pendulum.velocity_from_energy(x_to, energy, omega0))
    t_to = 2.0 + 0.37 / FS  # between frames: interpolation is exercised
    t = np.arange(1.0, 3.0, 1 / FS)
    x, xdot = pendulum.lipm_state(x_to, xdot_to, omega0, t - t_to)  # LIPM through the toe-off state
    ax = np.array(axis, dtype=float)
    samples = _samples(t, x, xdot, "right", ax)
    events = [GaitEvent(int(1.8 * NS_PER_S), "right", "heel_contact"),
              GaitEvent(int(round(t_to * NS_PER_S)), "left", "toe_off")]
    steps, issues = _run(StepChecker(_cfg()), samples, events)
    assert len(steps) == 1, issues
    s = steps[0]
    assert (s.side, s.stance, s.progression, s.step) == ("left", "right", axis_name, 1)
    # linear interpolation between 10 ms frames of a smooth LIPM: sub-mm, sub-mm/s
    assert s.com_x == pytest.approx(x_to, abs=2e-4)
    assert s.com_xdot == pytest.approx(xdot_to, abs=2e-3)
    in_ds = (t >= 1.8) & (t <= t_to)
    omega = float(pendulum.natural_frequency(np.hypot(x[in_ds], HEIGHT).mean()))
    assert s.omega == pytest.approx(omega, rel=1e-12)
    assert s.energy == pytest.approx(float(pendulum.orbital_energy(s.com_x, s.com_xdot, s.omega)), abs=1e-15)
    assert s.margin == pytest.approx(s.com_x + s.com_xdot / s.omega)
    assert s.holds == (s.com_xdot > -s.omega * s.com_x)
    if abs(energy) > 0.01:
        assert s.holds == (energy > 0)


def test_no_step_without_an_observed_double_support() -> None:
    t = np.arange(1.0, 3.0, 1 / FS)
    samples = _samples(t, np.full_like(t, -0.1), np.full_like(t, 0.5), "right", np.array([1.0, 0.0]))
    # toe-off with no heel contact of the stance foot before it
    steps, _ = _run(StepChecker(_cfg()), samples, [GaitEvent(2 * NS_PER_S, "left", "toe_off")])
    assert steps == []
    # the stance foot left the ground after its heel contact: no double support either
    events = [GaitEvent(int(1.2 * NS_PER_S), "right", "heel_contact"),
              GaitEvent(int(1.5 * NS_PER_S), "right", "toe_off"),
              GaitEvent(2 * NS_PER_S, "left", "toe_off")]
    steps, _ = _run(StepChecker(_cfg()), samples, events)
    assert steps == []


def test_invalid_com_gives_an_issue_not_a_wrong_verdict() -> None:
    t = np.arange(1.0, 3.0, 1 / FS)
    x = np.full_like(t, -0.1)
    x[(t > 1.9) & (t < 1.95)] = np.nan
    samples = _samples(t, x, np.full_like(t, 0.5), "right", np.array([1.0, 0.0]))
    events = [GaitEvent(int(1.8 * NS_PER_S), "right", "heel_contact"), GaitEvent(2 * NS_PER_S, "left", "toe_off")]
    steps, issues = _run(StepChecker(_cfg()), samples, events)
    assert steps == []
    assert any("COM invalid" in i.message for i in issues)


def test_backwards_com_stamps_reset_and_give_no_false_step() -> None:
    t = np.arange(1.0, 3.0, 1 / FS)
    ax = np.array([1.0, 0.0])
    first = _samples(t, np.full_like(t, -0.1), np.full_like(t, 0.5), "right", ax)
    checker = StepChecker(_cfg())
    for c in first[:150]:
        checker.add_com(c)
    checker.add_event(GaitEvent(int(1.8 * NS_PER_S), "right", "heel_contact"))
    # the source restarts at t = 1 s (a bag loop) before the toe-off at 2.6 s is seen
    _, issues = checker.add_com(first[0])
    assert any("backwards" in i.message for i in issues)
    steps, _ = checker.add_event(GaitEvent(int(2.6 * NS_PER_S), "left", "toe_off"))
    for c in first[1:]:
        s, _ = checker.add_com(c)
        steps += s
    assert steps == []  # the heel contact before the loop does not pair with a toe-off after it


def test_fixed_progression_axis_is_used() -> None:
    t = np.arange(1.0, 3.0, 1 / FS)
    samples = _samples(t, np.full_like(t, -0.1), np.full_like(t, 0.5), "right", np.array([1.0, 0.0]))
    events = [GaitEvent(int(1.8 * NS_PER_S), "right", "heel_contact"), GaitEvent(2 * NS_PER_S, "left", "toe_off")]
    steps, _ = _run(StepChecker(_cfg(progression_axis="-x")), samples, events)
    assert steps[0].progression == "-x" and steps[0].com_x == pytest.approx(0.1)
