"""Synthetic walking (core/synthetic.py): the ground truth is exact and self-consistent."""
from __future__ import annotations

import time
from functools import lru_cache

import numpy as np
import pytest

from ballistic_ros.core import pendulum
from ballistic_ros.core.config import load_config
from ballistic_ros.core.records import NS_PER_S
from ballistic_ros.core.segments import SegmentModel
from ballistic_ros.core.synthetic import (LOAD_TOPICS, SyntheticGait, direction_vectors, generate_gait,
                                          quintic_coefficients)

DIRECTIONS = ("+x", "-x", "+y", "-y")


@lru_cache(maxsize=None)
def _gait(seed: int = 0, direction: str = "+x", **kw: object) -> SyntheticGait:
    return generate_gait(seed=seed, direction=direction, **kw)  # type: ignore[arg-type]


def _foot_load(g: SyntheticGait, foot: str) -> np.ndarray:
    return g.loads[f"/insole/{foot}/heel"] + g.loads[f"/insole/{foot}/toe"]


# ---------------------------------------------------------------------------------------------
# The pendulum formulas the truth is built on
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("energy", [-0.08, 0.0, 0.05, 0.25])
def test_lipm_closed_form_conserves_energy(energy: float) -> None:
    omega = 3.3
    x0 = -0.15
    xdot0 = float(pendulum.velocity_from_energy(x0, energy, omega))
    t = np.linspace(0.0, 1.0, 1001)
    x, xdot = pendulum.lipm_state(x0, xdot0, omega, t)
    e = pendulum.orbital_energy(x, xdot, omega)
    assert np.max(np.abs(e - energy)) < 1e-9
    # and it solves xddot = omega^2 x (second differences)
    dt = t[1] - t[0]
    acc = (x[2:] - 2 * x[1:-1] + x[:-2]) / dt ** 2
    np.testing.assert_allclose(acc, omega ** 2 * x[1:-1], rtol=1e-5, atol=1e-6)


def test_equation_8_inverts_equation_2() -> None:
    rng = np.random.default_rng(1)
    x = rng.uniform(-0.3, 0.0, 200)
    xdot = rng.uniform(0.0, 1.5, 200)
    omega = rng.uniform(2.5, 4.0, 200)
    e = pendulum.orbital_energy(x, xdot, omega)
    np.testing.assert_allclose(pendulum.velocity_from_energy(x, e, omega), xdot, atol=1e-12)
    np.testing.assert_allclose(pendulum.orbital_energy(x, pendulum.velocity_from_energy(x, e, omega), omega),
                               e, atol=1e-12)
    with pytest.raises(ValueError):
        pendulum.velocity_from_energy(-0.1, -1.0, 3.0)


def test_boundary_state_has_zero_energy_and_converges_to_the_ankle() -> None:
    omega, x0 = 3.2, -0.14
    xdot0 = -omega * x0
    assert abs(float(pendulum.orbital_energy(x0, xdot0, omega))) < 1e-15
    assert abs(float(pendulum.capture_margin(x0, xdot0, omega))) < 1e-15
    assert not pendulum.condition_holds(x0, xdot0, omega)          # strict inequality
    assert pendulum.condition_holds(x0, xdot0 + 1e-6, omega)
    t = np.linspace(0.0, 3.0, 301)
    x, xdot = pendulum.lipm_state(x0, xdot0, omega, t)
    np.testing.assert_allclose(x, x0 * np.exp(-omega * t), atol=1e-12)
    np.testing.assert_allclose(xdot, -omega * x, atol=1e-12)        # stays on the boundary
    assert np.all(np.diff(x) > 0) and np.all(x < 0)                 # approaches, never passes
    assert abs(x[-1]) < 1e-4 * abs(x0)
    assert pendulum.time_to_reach(x0, xdot0, omega, 0.0) == float("inf")
    # a little more energy passes the ankle, a little less turns back
    assert np.isfinite(pendulum.time_to_reach(x0, xdot0 * 1.01, omega, 0.0))
    xb, _ = pendulum.lipm_state(x0, xdot0 * 0.99, omega, t)
    assert xb.max() < 0 and xb[-1] < xb.max()


def test_quintic_matches_both_end_states() -> None:
    c = quintic_coefficients(0.3, 0.7, 2.0, 0.41, 0.5, -1.3, 0.12)
    tau = np.array([0.0, 1.0])
    p = sum(c[i] * tau ** i for i in range(6))
    d1 = sum(i * c[i] * tau ** (i - 1) for i in range(1, 6)) / 0.12
    d2 = sum(i * (i - 1) * c[i] * tau ** (i - 2) for i in range(2, 6)) / 0.12 ** 2
    np.testing.assert_allclose(p, [0.3, 0.41], atol=1e-14)
    np.testing.assert_allclose(d1, [0.7, 0.5], atol=1e-12)
    np.testing.assert_allclose(d2, [2.0, -1.3], atol=1e-10)


# ---------------------------------------------------------------------------------------------
# The generated walk
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("direction", DIRECTIONS)
def test_com_equals_segment_model_com_of_the_markers(direction: str) -> None:
    g = _gait(3, direction)
    cfg = load_config(overrides=g.params)
    model = SegmentModel(cfg)
    com = model.body_com(model.compute(g.markers)[0])
    assert np.max(np.abs(com - g.com)) < 1e-6
    assert g.info["placement_residual_m"] < 1e-9
    assert g.marker_names == tuple(cfg.markers.markers)
    assert g.markers.shape == (len(g.marker_stamps_ns), 14, 3)
    assert g.marker_stamps_ns.dtype == np.int64 and g.load_stamps_ns.dtype == np.int64


def test_params_configure_the_pipeline() -> None:
    g = _gait()
    assert g.params["body_mass_kg"] == 70.0 and g.params["height_m"] == 1.75
    assert g.params["subject_id"] == "synthetic"
    assert "progression_axis" not in g.params
    cfg = load_config(overrides=g.params)
    assert cfg.progression_axis is None and cfg.subject_id == "synthetic"


@pytest.mark.parametrize("seed", [0, 5])
def test_stance_foot_markers_are_constant_during_stance(seed: int) -> None:
    g = _gait(seed)
    idx = {m: i for i, m in enumerate(g.marker_names)}
    t = g.marker_stamps_ns
    checked = 0
    for foot, pre in (("left", "L_"), ("right", "R_")):
        evs = [e for e in g.events if e.foot == foot]
        intervals = []
        if evs[0].kind == "toe_off":                       # in stance when the recording starts
            intervals.append((t[0], evs[0].stamp_ns))
        for a, b in zip(evs, evs[1:]):
            if a.kind == "heel_contact" and b.kind == "toe_off":
                intervals.append((a.stamp_ns, b.stamp_ns))
        if evs[-1].kind == "heel_contact":
            intervals.append((evs[-1].stamp_ns, t[-1]))
        for lo, hi in intervals:
            m = (t >= lo) & (t <= hi)
            for name in ("HEE", "TOE", "ANK"):
                pts = g.markers[m, idx[pre + name]]
                assert np.max(np.abs(pts - pts[0])) < 1e-12, (foot, name, lo, hi)
            checked += 1
        # and the foot moves in swing (between its toe-off and next heel contact)
        for a, b in zip(evs, evs[1:]):
            if a.kind == "toe_off":
                m = (t > a.stamp_ns) & (t < b.stamp_ns)
                ank = g.markers[m, idx[pre + "ANK"]]
                assert np.ptp(ank[:, 2]) > 0.04 and np.linalg.norm(ank[-1] - ank[0]) > 0.3
    assert checked >= 10


def test_legs_keep_their_lengths_and_bend_forward() -> None:
    for seed in range(6):
        g = _gait(seed, "+y")
        assert g.info["max_leg_stretch"] < 1.0
        idx = {m: i for i, m in enumerate(g.marker_names)}
        e, _ = direction_vectors("+y")
        for pre in ("L_", "R_"):
            hip, knee, ank = (g.markers[:, idx[pre + n]] for n in ("GTR", "KNE", "ANK"))
            thigh = np.linalg.norm(knee - hip, axis=1)
            shank = np.linalg.norm(ank - knee, axis=1)
            assert np.ptp(thigh) < 1e-9 and np.ptp(shank) < 1e-9
            np.testing.assert_allclose(thigh[0], 0.245 * 1.75, atol=1e-9)
            # knee in front of the hip-ankle line
            mid = 0.5 * (hip + ank)
            assert np.all((knee - mid) @ e > 0)


def test_events_alternate_and_heel_contact_precedes_the_other_toe_off() -> None:
    g = _gait(2)
    stamps = [e.stamp_ns for e in g.events]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    assert all(e.source == "load" for e in g.events)
    for foot in ("left", "right"):
        kinds = [e.kind for e in g.events if e.foot == foot]
        assert all(a != b for a, b in zip(kinds, kinds[1:])), kinds
    # global order: HC (foot A), TO (foot B), HC (foot B), TO (foot A), ...
    assert g.events[0].kind == "heel_contact" and g.events[-1].kind == "toe_off"
    for hc, to in zip(g.events[0::2], g.events[1::2]):
        assert hc.kind == "heel_contact" and to.kind == "toe_off" and hc.foot != to.foot
    assert len(g.steps) == len(g.events) // 2 == 12
    for s, (hc, to) in zip(g.steps, zip(g.events[0::2], g.events[1::2])):
        assert (s.heel_contact_ns, s.stance) == (hc.stamp_ns, hc.foot)
        assert (s.toe_off_ns, s.side) == (to.stamp_ns, to.foot)
        assert s.stance != s.side and s.heel_contact_ns < s.toe_off_ns


def test_recording_window_and_clocks() -> None:
    g = _gait(4, marker_rate_hz=100.0, load_rate_hz=500.0, start_time_s=1.0)
    m = g.marker_stamps_ns
    assert m[0] == NS_PER_S
    assert np.all(m % 10_000_000 == 0) and np.all(np.diff(m) == 10_000_000)
    assert np.all(np.diff(g.load_stamps_ns) == 2_000_000)
    assert g.load_stamps_ns[0] > m[0] and g.load_stamps_ns[0] % 2_000_000 != 0   # own clock
    assert abs(g.load_stamps_ns[-1] - m[-1]) < 10_000_000           # same recording span
    assert g.events[0].stamp_ns - m[0] >= 0.5 * NS_PER_S
    assert m[-1] - g.steps[-1].toe_off_ns >= 0.5 * NS_PER_S
    assert set(g.loads) == set(LOAD_TOPICS)
    assert all(v.shape == g.load_stamps_ns.shape for v in g.loads.values())
    g250 = _gait(4, marker_rate_hz=250.0)
    assert np.all(np.diff(g250.marker_stamps_ns) == 4_000_000)


@pytest.mark.parametrize("noise", [0.0, 2.0])
def test_summed_loads_cross_the_thresholds_at_the_event_times(noise: float) -> None:
    g = _gait(1, noise_n=noise)
    bw = g.body_mass_kg * 9.80665
    tl = g.load_stamps_ns
    period = int(np.median(np.diff(tl)))
    for e in g.events:
        f = _foot_load(g, e.foot)
        thr = (0.05 if e.kind == "heel_contact" else 0.03) * bw
        above = f > thr
        flips = np.nonzero(above[1:] != above[:-1])[0]
        crossings = []
        for i in flips:
            if above[i + 1] == (e.kind == "heel_contact"):
                frac = (thr - f[i]) / (f[i + 1] - f[i])
                crossings.append(tl[i] + frac * (tl[i + 1] - tl[i]))
        nearest = min(crossings, key=lambda c: abs(c - e.stamp_ns))
        assert abs(nearest - e.stamp_ns) <= period, (e, nearest)
        # exactly one crossing of that kind near the event (no chatter)
        assert sum(abs(c - e.stamp_ns) < 0.1 * NS_PER_S for c in crossings) == 1


def test_load_profile_is_plausible() -> None:
    g = _gait(6, noise_n=0.0)
    bw = g.body_mass_kg * 9.80665
    left, right = _foot_load(g, "left"), _foot_load(g, "right")
    total = left + right
    assert min(v.min() for v in g.loads.values()) >= 0.0
    assert 0.6 < total.min() / bw < 1.0 < total.max() / bw < 1.4    # double hump around BW
    tl = g.load_stamps_ns
    for s in g.steps:  # double support: the weight moves from the leaving foot to the stance foot
        m = (tl > s.heel_contact_ns) & (tl < s.toe_off_ns)
        lead = (left if s.stance == "left" else right)[m]
        assert np.all(np.diff(lead) >= 0) and np.allclose(total[m], bw)
    # heel share falls through the stance, toe share rises
    heel, toe = g.loads["/insole/left/heel"], g.loads["/insole/left/toe"]
    hc = [e.stamp_ns for e in g.events if e.foot == "left" and e.kind == "heel_contact"][0]
    to = [e.stamp_ns for e in g.events if e.foot == "left" and e.kind == "toe_off" and e.stamp_ns > hc][0]
    m = (tl > hc) & (tl < to)
    share = heel[m] / (heel[m] + toe[m])
    assert np.all(np.diff(share) < 0) and share[0] > 0.9 and share[-1] < 0.1


def test_truth_has_steps_that_hold_and_steps_that_fail() -> None:
    for seed in range(5):
        g = _gait(seed)
        holds = [s.holds for s in g.steps]
        assert any(holds) and not all(holds)
        assert sum(s.design_energy <= -0.06 for s in g.steps) >= 2
        assert sum(s.design_energy >= 0.06 for s in g.steps) >= 5
        for s in g.steps:
            assert s.holds == (s.energy > 0) == (s.margin > 0)
            assert s.holds == (s.com_xdot > -s.omega * s.com_x)
            assert -0.2 < s.com_x < 0 and s.com_xdot > 0
            # the double-support omega differs slightly from the single-support one
            assert abs(s.omega - s.design_omega) < 0.05
            assert abs(s.energy - s.design_energy) < 0.003


def test_truth_is_the_exact_lipm_state_of_the_model() -> None:
    g = _gait(0, "-x")
    e, _ = direction_vectors("-x")
    for s in g.steps:
        assert s.energy == pytest.approx(0.5 * s.com_xdot ** 2 - 0.5 * s.omega ** 2 * s.com_x ** 2, abs=1e-15)
        assert s.margin == pytest.approx(s.com_x + s.com_xdot / s.omega, abs=1e-15)
        # with the single-support omega the toe-off state carries the drawn energy
        e_design = pendulum.orbital_energy(s.com_x, s.com_xdot, s.design_omega)
        assert float(e_design) == pytest.approx(s.design_energy, abs=1e-9)


def test_com_is_smooth() -> None:
    g = generate_gait(seed=2, n_steps=6, marker_rate_hz=1000.0)
    dt = 1e-3
    x = g.com
    v = np.gradient(x, dt, axis=0)
    a = (x[2:] - 2 * x[1:-1] + x[:-2]) / dt ** 2
    assert np.max(np.abs(a)) < 5.0                      # no velocity jumps (C1)
    assert np.max(np.abs(np.diff(a, axis=0))) < 0.6     # no acceleration jumps (C2)
    e, _ = direction_vectors("+x")
    assert np.min(v[:, :] @ e) > 0.05                    # always walking forward


#: Peak horizontal COM jerk allowed around every event (m/s^3): a 10 Hz low-pass must be able
#: to keep the toe-off velocity, so the COM may not change its acceleration abruptly there.
JERK_MAX = 25.0
JERK_WINDOW_NS = 150_000_000


@pytest.mark.parametrize("seed", range(6))
def test_com_jerk_is_moderate_around_every_event(seed: int) -> None:
    direction = DIRECTIONS[seed % 4]
    g = _gait(seed, direction, marker_rate_hz=1000.0)
    e, _ = direction_vectors(direction)
    s = g.com @ e
    dt = 1e-3
    jerk = (s[3:] - 3 * s[2:-1] + 3 * s[1:-2] - s[:-3]) / dt ** 3     # centred at half samples
    t_jerk = g.marker_stamps_ns[1:-2] + 500_000
    assert np.all(np.diff(g.marker_stamps_ns) == 1_000_000)
    checked = 0
    for ev in g.events:
        near = np.abs(t_jerk - ev.stamp_ns) <= JERK_WINDOW_NS
        assert np.count_nonzero(near) > 250
        peak = float(np.max(np.abs(jerk[near])))
        assert peak <= JERK_MAX, (ev, peak)
        checked += 1
    assert checked == len(g.events) == 24
    # and nowhere else much more abrupt, acceleration moderate
    assert np.max(np.abs(jerk)) <= 1.5 * JERK_MAX
    assert np.max(np.abs(np.diff(s, 2))) / dt ** 2 < 3.0
    # double supports of a slow walk, long enough that the landing foot has settled when a
    # 10 Hz low-pass window centred at the toe-off reaches back
    ds = np.array([(st.toe_off_ns - st.heel_contact_ns) / NS_PER_S for st in g.steps])
    assert ds.min() >= 0.12 and 0.14 <= float(np.median(ds)) <= 0.25 and ds.max() <= 0.3


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("rate", [100.0, 200.0])
def test_low_pass_filtered_toe_off_velocity_matches_the_truth(seed: int, rate: float) -> None:
    # the pipeline's filter (core/filtering.py, configured cut-off and lag) on the COM and the
    # stance ankle, evaluated like core/steps.py: the synthetic COM has no content the filter
    # removes, so the velocity at every toe-off comes out right
    from ballistic_ros.core.filtering import LowpassDesign, filter_batch

    g = _gait(seed, "+x", marker_rate_hz=rate)
    cfg = load_config(overrides=g.params)
    ankles = g.markers[:, [g.marker_names.index("L_ANK"), g.marker_names.index("R_ANK")]].reshape(-1, 6)
    _, vel = filter_batch(np.concatenate([g.com, ankles], axis=1), LowpassDesign(rate, cfg.cutoff_hz, cfg.lag_s))
    e, _ = direction_vectors("+x")
    t = g.marker_stamps_ns
    for s in g.steps:
        col = 3 if s.stance == "left" else 6
        rel = (vel[:, 0:3] - vel[:, col:col + 3]) @ e
        xdot = float(np.interp(s.toe_off_ns, t, rel))
        assert abs(xdot - s.com_xdot) < 0.003, (s, xdot)


def test_same_seed_same_gait_other_seed_other_gait() -> None:
    a = generate_gait(seed=11, n_steps=6)
    b = generate_gait(seed=11, n_steps=6)
    c = generate_gait(seed=12, n_steps=6)
    assert np.array_equal(a.markers, b.markers) and np.array_equal(a.marker_stamps_ns, b.marker_stamps_ns)
    assert all(np.array_equal(a.loads[k], b.loads[k]) for k in a.loads)
    assert a.steps == b.steps and a.events == b.events
    assert a.steps != c.steps
    assert a.markers.shape != c.markers.shape or not np.allclose(a.markers, c.markers)


def test_all_directions_give_the_same_truth() -> None:
    ref = _gait(8, "+x")
    e_ref, n_ref = direction_vectors("+x")
    for d in DIRECTIONS[1:]:
        g = _gait(8, d)
        assert g.progression_axis == d
        assert [e for e in g.events] == ref.events
        assert len(g.steps) == len(ref.steps)
        for a, b in zip(g.steps, ref.steps):
            assert (a.side, a.stance, a.toe_off_ns, a.heel_contact_ns, a.holds) == \
                (b.side, b.stance, b.toe_off_ns, b.heel_contact_ns, b.holds)
            for f in ("com_x", "com_xdot", "omega", "energy", "margin"):
                assert abs(getattr(a, f) - getattr(b, f)) < 1e-9, (d, f)
        # the walk itself is the same, rotated: COM displacement along e, lateral along n
        e, n = direction_vectors(d)
        np.testing.assert_allclose((g.com - g.com[0]) @ e, (ref.com - ref.com[0]) @ e_ref, atol=1e-9)
        np.testing.assert_allclose((g.com - g.com[0]) @ n, (ref.com - ref.com[0]) @ n_ref, atol=1e-9)
        for k in g.loads:
            np.testing.assert_array_equal(g.loads[k], ref.loads[k])


def test_given_energies_are_used() -> None:
    energies = [0.2, -0.08, 0.1, 0.0, -0.05, 0.15]
    g = generate_gait(seed=3, n_steps=6, energies=energies)
    assert [s.design_energy for s in g.steps] == energies
    for s, en in zip(g.steps, energies):
        assert s.energy == pytest.approx(en, abs=0.003)
    with pytest.raises(ValueError, match="energies"):
        generate_gait(n_steps=5, energies=energies)
    with pytest.raises(ValueError, match="direction"):
        generate_gait(direction="x")


def test_other_subjects_scale() -> None:
    g = generate_gait(seed=1, n_steps=5, body_mass_kg=55.0, height_m=1.55, direction="-y")
    cfg = load_config(overrides=g.params)
    model = SegmentModel(cfg)
    assert np.max(np.abs(model.body_com(model.compute(g.markers)[0]) - g.com)) < 1e-6
    assert g.info["max_leg_stretch"] < 1.0
    bw = 55.0 * 9.80665
    f = _foot_load(g, "left") + _foot_load(g, "right")
    assert abs(np.median(f) / bw - 1.0) < 0.1


def test_fast_enough() -> None:
    generate_gait(seed=0, n_steps=2)  # warm caches (config files)
    t0 = time.perf_counter()
    generate_gait(seed=0, n_steps=12, marker_rate_hz=250.0)
    assert time.perf_counter() - t0 < 1.0


# ---------------------------------------------------------------------------------------------
# The demo bag writer (ballistic_ros/tools/make_demo_bag.py)
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_write_bag_round_trip(tmp_path, storage: str) -> None:
    import csv

    from ballistic_ros.bagio import bag_topics, decode_pointcloud_xyz, decode_wrench_fz, iter_raw
    from ballistic_ros.core.records import parse_time_ns
    from ballistic_ros.tools.make_demo_bag import TRUTH_HEADER, write_bag

    g = generate_gait(seed=5, n_steps=3, direction="-y")
    bag = tmp_path / "walk"
    write_bag(g, bag, storage=storage)
    assert bag_topics(bag) == {"/mocap/markers": "sensor_msgs/msg/PointCloud2",
                               **{t: "geometry_msgs/msg/WrenchStamped" for t in LOAD_TOPICS}}
    frames: list[tuple[int, np.ndarray]] = []
    loads: dict[str, list[tuple[int, float]]] = {t: [] for t in LOAD_TOPICS}
    last = -1
    for topic, _, log_ns, raw in iter_raw(bag):
        assert log_ns >= last
        last = log_ns
        if topic == "/mocap/markers":
            stamp, frame_id, xyz = decode_pointcloud_xyz(raw)
            assert frame_id == "mocap"
            frames.append((stamp, xyz))
        else:
            stamp, _, fz = decode_wrench_fz(raw)
            loads[topic].append((stamp, fz))
        assert stamp == log_ns                                   # log time = header stamp
    assert [s for s, _ in frames] == g.marker_stamps_ns.tolist()
    np.testing.assert_array_equal(np.stack([x for _, x in frames]), g.markers.astype(np.float32))
    for t in LOAD_TOPICS:
        assert [s for s, _ in loads[t]] == g.load_stamps_ns.tolist()
        np.testing.assert_array_equal([f for _, f in loads[t]], g.loads[t])
    # params file: a complete configuration for the pipeline
    cfg = load_config([tmp_path / "walk.yaml"])
    assert (cfg.body_mass_kg, cfg.height_m, cfg.subject_id) == (70.0, 1.75, "synthetic")
    assert cfg.events.on_fraction == 0.05 and cfg.progression_axis is None
    rows = list(csv.reader(open(tmp_path / "walk.truth.csv")))
    assert tuple(rows[0]) == TRUTH_HEADER and len(rows) == 1 + len(g.steps)
    for row, s in zip(rows[1:], g.steps):
        assert parse_time_ns(row[3]) == s.toe_off_ns and row[1:3] == [s.side, s.stance]
        assert float(row[7]) == pytest.approx(s.energy, abs=1e-9) and row[9] == str(s.holds).lower()


def test_make_demo_bag_cli_refuses_to_overwrite(tmp_path, capsys) -> None:
    from ballistic_ros.tools.make_demo_bag import main

    out = tmp_path / "bags" / "demo"
    assert main([str(out), "--steps", "2", "--seed", "1"]) == 0
    assert out.is_dir() and (tmp_path / "bags" / "demo.yaml").is_file()
    first = (tmp_path / "bags" / "demo.truth.csv").read_text()
    assert main([str(out), "--steps", "2"]) == 1
    assert "--force" in capsys.readouterr().err
    assert main([str(out), "--steps", "3", "--seed", "2", "--force"]) == 0
    assert (tmp_path / "bags" / "demo.truth.csv").read_text() != first
    assert sorted(p.name for p in (tmp_path / "bags").iterdir()) == ["demo", "demo.truth.csv", "demo.yaml"]
