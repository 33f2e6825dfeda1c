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


def _samples(t: np.ndarray, x: np.ndarray, xdot: np.ndarray, stance: str, axis: np.ndarray,
             ankle_speed: float = 0.0, ground_speed: float = 0.0) -> list[ComSample]:
    """ComSamples whose COM relative to the stance ankle is (x along axis, 0, HEIGHT), the COM moving at
    xdot along axis relative to the ground; the ground moves at ``ground_speed`` along the axis in the lab
    (a treadmill belt when negative) and the stance ankle at ``ankle_speed`` (a foot still rolling onto the
    ground moves faster than the ground)."""
    out = []
    for ti, xi, vi in zip(t, x, xdot):
        rel = np.array([xi * axis[0], xi * axis[1], HEIGHT])
        lab_vel = np.array([(vi + ground_speed) * axis[0], (vi + ground_speed) * axis[1], 0.0])
        vel = lab_vel - ankle_speed * np.array([axis[0], axis[1], 0.0])  # d/dt (COM - ankle)
        far = np.full(3, 5.0)  # the other ankle: irrelevant
        rl, vl, rr, vr = (rel, vel, far, vel) if stance == "left" else (far, vel, rel, vel)
        # no marker noise, no model sensitivity: the uncertainty is the event timing's alone
        out.append(ComSample(int(round(ti * NS_PER_S)), rel + 1.0, lab_vel, rl, vl, rr, vr, False,
                             np.zeros(4), np.zeros(3), np.zeros(3)))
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
@pytest.mark.parametrize("heading", [0.0, 180.0, 90.0, 270.0, 20.0, 45.0, 135.0, 200.0])
def test_step_values_match_the_closed_form(energy: float, heading: float) -> None:
    omega0 = float(pendulum.natural_frequency(HEIGHT))
    x_to = -0.12
    xdot_to = float(pendulum.velocity_from_energy(x_to, energy, omega0))
    t_to = 2.0 + 0.37 / FS  # between frames: interpolation is exercised
    t = np.arange(1.0, 3.0, 1 / FS)
    x, xdot = pendulum.lipm_state(x_to, xdot_to, omega0, t - t_to)  # LIPM through the toe-off state
    ax = np.array([np.cos(np.radians(heading)), np.sin(np.radians(heading))])
    samples = _samples(t, x, xdot, "right", ax)
    events = [GaitEvent(int(1.8 * NS_PER_S), "right", "heel_contact"),
              GaitEvent(int(round(t_to * NS_PER_S)), "left", "toe_off")]
    steps, issues = _run(StepChecker(_cfg()), samples, events)
    assert len(steps) == 1, issues
    s = steps[0]
    assert (s.side, s.stance, s.step) == ("left", "right", 1)
    assert s.heading_deg == pytest.approx(heading, abs=1e-6)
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
    assert steps[0].heading_deg == 180.0 and steps[0].com_x == pytest.approx(0.1)


def _one_step(cfg, ankle_speed: float = 0.0, heading: float = 0.0, x_to: float = -0.12,
              xdot_to: float = 0.45, ground_speed: float = 0.0):
    """One toe-off at 2.0037 s after a double support from 1.8 s; a LIPM through (x_to, xdot_to)."""
    omega0 = float(pendulum.natural_frequency(HEIGHT))
    t_to = 2.0 + 0.37 / FS
    t = np.arange(1.0, 3.0, 1 / FS)
    x, xdot = pendulum.lipm_state(x_to, xdot_to, omega0, t - t_to)
    ax = np.array([np.cos(np.radians(heading)), np.sin(np.radians(heading))])
    samples = _samples(t, x, xdot, "right", ax, ankle_speed, ground_speed)
    events = [GaitEvent(int(1.8 * NS_PER_S), "right", "heel_contact"),
              GaitEvent(int(round(t_to * NS_PER_S)), "left", "toe_off")]
    steps, issues = _run(StepChecker(cfg), samples, events)
    assert len(steps) == 1, issues
    return steps[0]


@pytest.mark.parametrize("ankle_speed", [0.05, 0.13])
def test_com_velocity_is_relative_to_the_ground_not_to_a_rolling_ankle(ankle_speed: float) -> None:
    """The study's xdot: the COM velocity with the stance ankle as the pivot at rest. A stance ankle still
    rolling forward at the toe-off (0.05-0.13 m/s on the Vicon trials) must not lower it."""
    still = _one_step(_cfg())
    rolling = _one_step(_cfg(), ankle_speed=ankle_speed)
    assert rolling.com_xdot == pytest.approx(0.45, abs=2e-3)
    assert rolling.com_xdot == pytest.approx(still.com_xdot, abs=1e-12)
    assert rolling.energy == pytest.approx(still.energy, abs=1e-12)


@pytest.mark.parametrize("belt", [1.0, 1.3])
def test_treadmill_belt_speed_gives_the_overground_state(belt: float) -> None:
    """On a treadmill the stance ankle moves backwards with the belt and the lab COM nearly stands still:
    with the belt speed given, the step is the overground one."""
    over = _one_step(_cfg())
    tread = _one_step(_cfg(treadmill_belt_speed_mps=belt), ankle_speed=-belt, ground_speed=-belt)
    assert (tread.com_x, tread.omega) == (pytest.approx(over.com_x), pytest.approx(over.omega))
    assert tread.com_xdot == pytest.approx(over.com_xdot, abs=1e-9)
    assert tread.energy == pytest.approx(over.energy, abs=1e-9)
    with pytest.raises(Exception, match="treadmill_belt_speed_mps"):
        StepChecker(_cfg(treadmill_belt_speed_mps=-1.0))


@pytest.mark.parametrize("heading", [20.0, 45.0, 135.0, 200.0])
def test_a_heading_in_degrees_fixes_the_progression(heading: float) -> None:
    detected = _one_step(_cfg(), heading=heading)
    fixed = _one_step(_cfg(progression_axis=heading), heading=heading)
    assert fixed.heading_deg == pytest.approx(heading)
    assert fixed.energy == pytest.approx(detected.energy, abs=1e-9)
    # a heading 90 degrees off sees no forward motion at all: x = 0, xdot = 0
    off = _one_step(_cfg(progression_axis=heading + 90.0), heading=heading)
    assert off.com_x == pytest.approx(0.0, abs=1e-9) and off.com_xdot == pytest.approx(0.0, abs=1e-9)


def test_omega_mode_subject_changes_the_energy_by_the_omega_difference_alone() -> None:
    """Switching omega per step -> the subject's running mean changes the energy by exactly
    -1/2 (omega_s^2 - omega^2) x^2 (the same x and xdot)."""
    cfg_step, cfg_subject = _cfg(), _cfg(omega_mode="subject")
    t = np.arange(1.0, 6.0, 1 / FS)
    omegas = []
    per_mode = {}
    for mode, cfg in (("step", cfg_step), ("subject", cfg_subject)):
        checker = StepChecker(cfg)
        steps = []
        # three steps on one stance foot pattern, with COM heights 0.85, 0.90, 0.95 m (different omegas)
        for k, height in enumerate((0.85, 0.90, 0.95)):
            t0 = 1.0 + 1.5 * k
            tk = t[(t >= t0) & (t < t0 + 1.5)]
            x = -0.12 + 0.5 * (tk - (t0 + 0.7))
            rel_rows = [np.array([xi, 0.0, height]) for xi in x]
            far = np.full(3, 5.0)
            stance = "right" if k % 2 == 0 else "left"
            side = "left" if stance == "right" else "right"
            for ev in (GaitEvent(int((t0 + 0.5) * NS_PER_S), stance, "heel_contact"),
                       GaitEvent(int((t0 + 0.7) * NS_PER_S), side, "toe_off")):
                steps += checker.add_event(ev)[0]
            for ti, rel in zip(tk, rel_rows):
                v = np.array([0.5, 0.0, 0.0])
                rl, rr = (rel, far) if stance == "left" else (far, rel)
                steps += checker.add_com(ComSample(int(round(ti * NS_PER_S)), rel, v, rl, v, rr, v))[0]
        per_mode[mode] = steps
    step_steps, subject_steps = per_mode["step"], per_mode["subject"]
    assert len(step_steps) == len(subject_steps) == 3
    omegas = [s.omega for s in step_steps]
    assert len(set(round(w, 6) for w in omegas)) == 3
    for k, (a, b) in enumerate(zip(step_steps, subject_steps)):
        assert b.omega == pytest.approx(np.mean(omegas[:k + 1]), rel=1e-12)
        assert (b.com_x, b.com_xdot) == (a.com_x, a.com_xdot)
        assert b.energy - a.energy == pytest.approx(-0.5 * (b.omega ** 2 - a.omega ** 2) * a.com_x ** 2, abs=1e-12)
    with pytest.raises(Exception, match="omega_mode"):
        StepChecker(_cfg(omega_mode="trial"))


def test_timing_uncertainty_is_de_dt_times_the_event_sd() -> None:
    """A COM moving at constant velocity (no pendulum): dE/dt = xdot (xddot - omega^2 x) = -omega^2 x xdot,
    so the timing part of energy_sd is |omega^2 x xdot| x SD(toe-off time) of the event's source."""
    from ballistic_ros.core.uncertainty import MODEL_AP_SD_M, TIMING_SD_S
    t = np.arange(1.0, 3.0, 1 / FS)
    t_to = 2.0
    x = -0.12 + 0.5 * (t - t_to)
    samples = _samples(t, x, np.full_like(t, 0.5), "right", np.array([1.0, 0.0]))
    for source in ("load", "kinematic", "reference"):
        events = [GaitEvent(int(1.8 * NS_PER_S), "right", "heel_contact"),
                  GaitEvent(int(t_to * NS_PER_S), "left", "toe_off", source)]
        steps, _ = _run(StepChecker(_cfg()), samples, events)
        s = steps[0]
        assert s.energy_sd_timing == pytest.approx(s.omega ** 2 * 0.12 * 0.5 * TIMING_SD_S[source], rel=1e-6)
        # the rest: the models' anterior-posterior spread moves x alone, d E = omega^2 |x| sd
        assert s.energy_sd_model == pytest.approx(s.omega ** 2 * 0.12 * MODEL_AP_SD_M, rel=1e-6)
        assert s.energy_sd ** 2 == pytest.approx(s.energy_sd_timing ** 2 + s.energy_sd_model ** 2, rel=1e-9)
        assert (f"{source}_events" in s.flags.split(";")) == (source != "load")


def test_flags_name_what_qualifies_a_step() -> None:
    t = np.arange(1.0, 3.0, 1 / FS)
    events = [GaitEvent(int(1.8 * NS_PER_S), "right", "heel_contact"), GaitEvent(2 * NS_PER_S, "left", "toe_off")]
    ahead = _samples(t, np.full_like(t, 0.05), np.full_like(t, 0.5), "right", np.array([1.0, 0.0]))
    s, = _run(StepChecker(_cfg()), ahead, events)[0]
    assert "outside_domain" in s.flags.split(";")  # x >= 0 at the toe-off: the condition says nothing
    normal = _samples(t, np.full_like(t, -0.1), np.full_like(t, 0.5), "right", np.array([1.0, 0.0]))
    s, = _run(StepChecker(_cfg()), normal, events)[0]
    assert s.flags == ""
    bridged = [ComSample(c.stamp_ns, c.lab, c.lab_vel, c.rel_left, c.rel_left_vel, c.rel_right, c.rel_right_vel,
                         1.9 < c.stamp_ns / NS_PER_S < 1.95, c.noise, c.hat_sens, c.hat_sens_vel) for c in normal]
    s, = _run(StepChecker(_cfg()), bridged, events)[0]
    assert s.flags == "interpolated_com"
    lower = _cfg(marker_set="plug_in_gait_lower")
    s, = _run(StepChecker(lower), normal, events)[0]
    assert s.flags == "hat_approximated"


@pytest.mark.parametrize("params, name", [({"omega_mode": "trial"}, "omega_mode"),
                                          ({"treadmill_belt_speed_mps": -1.0}, "treadmill_belt_speed_mps"),
                                          ({"treadmill_belt_speed_mps": "fast"}, "treadmill_belt_speed_mps"),
                                          ({"progression_axis": "north"}, "progression_axis"),
                                          ({"plausibility.max_load_bw": -2.0}, "plausibility.max_load_bw")])
def test_step_parameters_are_refused_when_the_config_is_loaded(params: dict, name: str) -> None:
    """Refused by load_config itself (so a node refuses them at start, exit 2, as the offline tools do)."""
    from ballistic_ros.core.errors import ConfigError
    with pytest.raises(ConfigError, match=name):
        _cfg(**params)


def test_flags_are_documented_names() -> None:
    """Every flag the checker sets on the synthetic walks and the stepping trials is one of STEP_FLAGS, and
    every name of STEP_FLAGS is in the README's Definitions."""
    from pathlib import Path

    from ballistic_ros.core.pipeline import run_pipeline
    from ballistic_ros.core.records import STEP_FLAGS
    from ballistic_ros.core.synthetic import generate_gait
    gait = generate_gait(seed=2, n_steps=6)
    seen: set[str] = set()
    for params in ({}, {"events.source": "kinematic"}, {"marker_set": "sagittal14", "omega_mode": "subject"}):
        cfg = load_config(overrides={**gait.params, **params})
        for s in run_pipeline(cfg, gait.marker_stamps_ns, gait.markers, gait.load_items).steps:
            seen |= set(filter(None, s.flags.split(";")))
    assert "kinematic_events" in seen and seen <= set(STEP_FLAGS)
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    definitions = readme[readme.index("## Definitions"):readme.index("## Topics and files")]
    assert all(f"`{name}`" in definitions for name in STEP_FLAGS)
