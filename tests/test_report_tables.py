"""CSV tables, cycles.csv, spatiotemporal parameters and summary.json (issue 7, item 1).

References: the simulated walk's truth (``sample_data/sim_normal``: exact q, q̇, q̈, events and the
generating speed and cadence), Vicon's own spatiotemporal parameters stored in the C3D
``ANALYSIS`` group of the PiG sample trials, and the column lists of DESIGN §4 written out here.
"""

from __future__ import annotations

import itertools
import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import REPO, shared_path

from pipeline.batch.cache import StageCache
from pipeline.batch.run import process_trial, run_stages
from pipeline.batch.sessions import discover
from pipeline.config import Settings, load_config
from pipeline.io.c3d import read_c3d
from pipeline.model.trial import GaitEvent
from pipeline.stages.cycles import PERCENT, Cycle, gait_cycles, time_normalise
from pipeline.stages.spatiotemporal import spatiotemporal

SIM = REPO / "sample_data" / "sim_normal"

# DESIGN §4, written out by hand.
JOINT_CENTRE_COLUMNS = ["time_s"] + [
    f"{p}_{a}_m"
    for p in ("r_hjc", "l_hjc", "r_kjc", "l_kjc", "r_ajc", "l_ajc", "head_top")
    for a in "xyz"
]
Q_NAMES = [
    "hat_angle",
    "r_thigh_angle",
    "r_shank_angle",
    "r_foot_angle",
    "l_thigh_angle",
    "l_shank_angle",
    "l_foot_angle",
]
CLINICAL = [f"{s}_{n}" for s in "rl" for n in ("hip_flexion", "knee_flexion", "ankle_dorsiflexion")]
KINEMATICS_POSITION_COLUMNS = (
    ["time_s", "head_x_m", "head_y_m"]
    + [f"{n}_deg" for n in Q_NAMES]
    + [f"{n}_deg" for n in CLINICAL]
)
KINEMATICS_RATE_COLUMNS = [
    f"head_{a}_{order}_{unit}" for order, unit in (("vel", "m_s"), ("acc", "m_s2")) for a in "xy"
] + [
    f"{n}_{order}_{unit}"
    for order, unit in (("vel", "deg_s"), ("acc", "deg_s2"))
    for n in Q_NAMES + CLINICAL
]
DYNAMICS_COLUMNS = (
    ["time_s"]
    + [f"{s}_{j}_moment_Nm" for s in "rl" for j in ("hip", "knee", "ankle")]
    + [f"{s}_{j}_power_W" for s in "rl" for j in ("hip", "knee", "ankle")]
    + [f"{s}_{j}_force_{a}_N" for s in "rl" for j in ("hip", "knee", "ankle") for a in "xy"]
    + ["hat_residual_force_x_N", "hat_residual_force_y_N", "hat_residual_moment_Nm"]
)
GRF_COLUMNS = (
    ["time_s"]
    + [
        c
        for s in "rl"
        for c in (
            [f"{s}_grf_{a}_N" for a in "xyz"]
            + [f"{s}_cop_{a}_m" for a in "xyz"]
            + [f"{s}_free_moment_Nm"]
        )
    ]
    + [f"{s}_grf_est_{a}_N" for s in "rl" for a in "xy"]
)
CYCLE_COLUMNS = ["side", "cycle", "percent", "variable", "value"]
UNIT = re.compile(r"_(s|m|deg|N|Nm|W|m_s|m_s2|deg_s|deg_s2|Nm_kg|W_kg)$")


def fixed_cutoff_config() -> dict:
    """The default configuration with a 20 Hz cutoff: residual analysis is ill-posed on the
    noise-free simulation (no noise floor to find)."""
    config = load_config()
    config["signals"] = {**config["signals"], "cutoff_hz": 20.0}
    return config


@pytest.fixture(scope="module")
def sim_out(tmp_path_factory) -> Path:
    """The simulated walk run through the whole pipeline with CSV output."""
    out = tmp_path_factory.mktemp("out")
    (job,) = [j for j in discover([SIM]) if j.trial_id == "walk"]
    result = process_trial(job, out, fixed_cutoff_config(), ["csv"], use_cache=False)
    assert result.status == "ok", result.cause
    return out / "sim_normal" / "walk"


@pytest.fixture(scope="module")
def truth() -> pd.DataFrame:
    return pd.read_csv(SIM / "walk_truth.csv")


def truth_walk() -> dict:
    """The simulated walk's construction: speed (m/s) and cadence (steps/min) in truth.json."""
    return json.loads((SIM / "walk_truth.json").read_text())["generation"]


def truth_events() -> list[GaitEvent]:
    data = json.loads((SIM / "walk_truth.json").read_text())
    return [GaitEvent(e["time_s"], e["side"], e["kind"], "truth") for e in data["events"]]


def test_every_csv_has_the_design_columns(sim_out):
    expected = {
        "joint_centres.csv": JOINT_CENTRE_COLUMNS,
        "kinematics.csv": KINEMATICS_POSITION_COLUMNS + KINEMATICS_RATE_COLUMNS,
        "dynamics.csv": DYNAMICS_COLUMNS,
        "grf.csv": GRF_COLUMNS,
        "cycles.csv": CYCLE_COLUMNS,
    }
    for name, columns in expected.items():
        table = pd.read_csv(sim_out / name)
        missing = [c for c in columns if c not in table.columns]
        assert not missing, f"{name} lacks {missing}"
        if name != "cycles.csv":
            unitless = [c for c in table.columns if not UNIT.search(c)]
            assert not unitless, f"{name}: columns without a unit {unitless}"
            assert table["time_s"].is_monotonic_increasing
    cycles = pd.read_csv(sim_out / "cycles.csv")
    assert all(UNIT.search(v) for v in cycles["variable"].unique())


def low_pass_alone(position: np.ndarray, rate_hz: float, cutoff_hz: float) -> tuple:
    """Rates of the exact q after a zero-lag 2nd-order Butterworth at ``cutoff_hz`` (Winter's
    double-pass correction 0.802) and central differences, written here with scipy alone: what
    the low-pass by itself costs, with exact markers and joint centres."""
    from scipy.signal import butter, sosfiltfilt

    sos = butter(2, cutoff_hz / 0.802, fs=rate_hz, output="sos")
    smooth = sosfiltfilt(sos, position, padtype="odd", padlen=50)
    velocity = np.gradient(smooth, 1.0 / rate_hz)
    acceleration = np.zeros_like(smooth)
    acceleration[1:-1] = (smooth[2:] - 2.0 * smooth[1:-1] + smooth[:-2]) * rate_hz**2
    return velocity, acceleration


def test_kinematics_rates_match_the_simulation_truth(sim_out, truth):
    """q̇ and q̈ against the exact ones (interior samples): within what the 20 Hz low-pass alone
    costs on the exact q (plus 5 % of it and 0.1 % of the signal: float32 markers, joint-centre
    reconstruction), so the stages before the filter add nothing of their own (measured: equal
    to 0.01 % of the signal); and 4 % (rates) and 15 % (accelerations) of the signal at most —
    the feet, turning fastest at foot off and before contact, lose the most (3 % and 13 %)."""
    kin = pd.read_csv(sim_out / "kinematics.csv")
    inner = slice(20, -20)
    rate = 1.0 / float(np.median(np.diff(truth["time_s"])))
    for name in ["head_x", "head_y", *Q_NAMES]:
        unit = "m" if name.startswith("head") else "deg"
        position = truth[f"{name}_{unit}"].to_numpy()
        alone = low_pass_alone(position, rate, 20.0)
        for k, (order, most) in enumerate((("vel", 0.04), ("acc", 0.15))):
            column = f"{name}_{order}_{unit}_{'s' if order == 'vel' else 's2'}"
            exact = truth[column].to_numpy()[inner]
            size = np.sqrt(np.mean(exact**2))
            error = np.sqrt(np.mean((kin[column].to_numpy()[inner] - exact) ** 2))
            filter_error = np.sqrt(np.mean((alone[k][inner] - exact) ** 2))
            assert error < 1.05 * filter_error + 0.001 * size, (column, error, filter_error)
            assert error < most * size, (column, error / size)
    # clinical-angle rates: knee = thigh − shank (METHODS §8.2), from the truth's segment rates
    exact = (truth["l_thigh_angle_vel_deg_s"] - truth["l_shank_angle_vel_deg_s"]).to_numpy()
    error = kin["l_knee_flexion_vel_deg_s"].to_numpy() - exact
    assert np.sqrt(np.mean(error[inner] ** 2)) < 0.03 * np.sqrt(np.mean(exact[inner] ** 2))


def test_cycles_csv_is_each_full_cycle_on_101_points(sim_out):
    summary = json.loads((sim_out / "summary.json").read_text())
    kin = pd.read_csv(sim_out / "kinematics.csv")
    cycles = pd.read_csv(sim_out / "cycles.csv")
    for side in "rl":
        strikes = sorted(
            e["time_s"]
            for e in summary["events_used"]
            if e["side"] == side and e["kind"] == "foot_strike"
        )
        own = cycles[(cycles.side == side) & (cycles.variable == "knee_flexion_deg")]
        assert own.cycle.nunique() == len(strikes) - 1
        for k, (start, end) in enumerate(itertools.pairwise(strikes)):
            curve = own[own.cycle == k].sort_values("percent")
            assert curve.percent.tolist() == list(range(101))
            t = start + curve.percent.to_numpy() / 100 * (end - start)
            expected = np.interp(t, kin.time_s, kin[f"{side}_knee_flexion_deg"])
            np.testing.assert_allclose(curve.value, expected, atol=1e-6)
    # moments per kg: the stance on a plate has values, the stance off the plates is empty
    dyn = pd.read_csv(sim_out / "dynamics.csv")
    mass = summary["subject"]["mass_kg"]["value"]
    ankle = cycles[(cycles.side == "r") & (cycles.variable == "ankle_moment_Nm_kg")]
    assert ankle.value.isna().any() and ankle.value.notna().any()
    strikes = sorted(
        e["time_s"]
        for e in summary["events_used"]
        if e["side"] == "r" and e["kind"] == "foot_strike"
    )
    for k, (start, end) in enumerate(itertools.pairwise(strikes)):
        curve = ankle[ankle.cycle == k].sort_values("percent").value.to_numpy()
        t = start + PERCENT / 100 * (end - start)
        expected = np.interp(t, dyn.time_s, dyn.r_ankle_moment_Nm / mass)
        both = np.isfinite(curve) & np.isfinite(expected)
        assert both.sum() >= 35  # at least the swing (~40 % of 101 points) has values
        np.testing.assert_allclose(curve[both], expected[both], atol=1e-6)


def test_time_normalise_on_a_ramp_and_across_a_gap():
    t = np.arange(0.0, 2.001, 0.01)
    cycle = Cycle("r", 0, 0.25, 1.25, None)
    np.testing.assert_allclose(time_normalise(t, 3.0 * t, cycle), 3.0 * (0.25 + PERCENT / 100))
    x = t.copy()
    x[100] = np.nan  # t = 1.00 s, i.e. 75 % of the cycle
    out = time_normalise(t, x, cycle)
    assert np.isnan(out[75]) and np.isfinite(out[74]) and np.isfinite(out[76])


def test_gait_cycles_keep_full_cycles_inside_the_record():
    events = [
        GaitEvent(0.1, "r", "foot_strike", "file"),
        GaitEvent(0.7, "r", "foot_off", "file"),
        GaitEvent(1.1, "r", "foot_strike", "file"),
        GaitEvent(2.1, "r", "foot_strike", "file"),
    ]
    cycles = gait_cycles(events, np.arange(0.0, 2.0, 0.01))
    assert [(c.start_s, c.end_s) for c in cycles["r"]] == [(0.1, 1.1)]
    assert cycles["r"][0].stance_percent == pytest.approx(60.0)
    assert cycles["l"] == []


def test_spatiotemporal_of_the_simulated_walk():
    """Truth events and the model heel: the speed and cadence the walk was built with (its
    truth.json); symmetric gait, so stance = 50 % + double support / 2 per side."""
    built = truth_walk()
    speed, cadence = built["speed_m_s"], built["cadence_steps_min"]
    (job,) = [j for j in discover([SIM]) if j.trial_id == "walk"]
    results = run_stages(job, Settings.from_config(load_config()), StageCache(None))
    kin = results.kinematics
    heel_x = {s: kin.points[f"{s}_heel"][:, 0] for s in "rl"}
    table = spatiotemporal(truth_events(), kin.time_s, heel_x)
    for side in "rl":
        mean = {k: v["mean"] for k, v in table[side]["mean"].items()}
        assert table[side]["mean"]["stride_time"]["n"] >= 2
        assert mean["stride_time"] == pytest.approx(120 / cadence, abs=1e-9)
        assert mean["step_time"] == pytest.approx(60 / cadence, abs=1e-9)
        assert mean["cadence"] == pytest.approx(cadence, abs=1e-6)
        assert mean["speed"] == pytest.approx(speed, abs=0.005)
        assert mean["stride_length"] == pytest.approx(speed * 120 / cadence, abs=0.006)
        assert mean["step_length"] == pytest.approx(speed * 60 / cadence, abs=0.006)
        assert mean["stance"] + mean["swing"] == pytest.approx(100.0)
        assert mean["double_support"] == pytest.approx(2 * (mean["stance"] - 50.0), abs=1e-6)
        assert mean["single_support"] == pytest.approx(100.0 - mean["stance"], abs=1e-6)


@pytest.mark.parametrize("name", ["PiG_Motion-FlatFoot-Full.c3d", "PiG_Motion-FlatFoot-Hole.c3d"])
def test_spatiotemporal_against_vicon_analysis(name):
    """Vicon Polygon's parameters in the C3D ANALYSIS group, from the file's own events.

    Vicon reports one cycle per side: the first whose events are all there (both feet's contacts
    and foot offs), as ours with no parameter missing. Times agree exactly (same events), lengths
    within 1 cm with the toe marker as the foot point (which is what reproduces Vicon's lengths;
    see pipeline.stages.spatiotemporal).
    """
    path = shared_path("btkdata", "PiG", name)
    (job,) = [j for j in discover([path.parent]) if j.path.name == name]
    results = run_stages(job, Settings.from_config(load_config()), StageCache(None))
    kin = results.kinematics
    events = [e for e in results.trial.events if e.source == "file"]
    toe_x = {s: kin.points[f"{s}_toe"][:, 0] for s in "rl"}
    table = spatiotemporal(events, kin.time_s, toe_x)
    analysis = read_c3d(path).parameters["ANALYSIS"]
    vicon = {
        (context[0].lower(), label): float(value)
        for label, context, value in zip(
            analysis["NAMES"], analysis["CONTEXTS"], analysis["VALUES"], strict=True
        )
    }
    for side in "rl":
        stride = vicon[side, "Stride Time"]
        ours = next(c for c in table[side]["cycles"] if None not in c.values())
        assert ours["stride_time"] == pytest.approx(stride, abs=1e-4)
        assert ours["step_time"] == pytest.approx(vicon[side, "Step Time"], abs=1e-4)
        assert ours["cadence"] == pytest.approx(vicon[side, "Cadence"], abs=0.01)
        assert ours["stance"] == pytest.approx(vicon[side, "Foot Off"], abs=0.01)
        assert ours["initial_double_support"] == pytest.approx(
            vicon[side, "Opposite Foot Off"], abs=0.01
        )
        assert 100 - ours["single_support"] - ours["initial_double_support"] == pytest.approx(
            100 - vicon[side, "Opposite Foot Contact"], abs=0.01
        )
        assert ours["double_support"] * stride / 100 == pytest.approx(
            vicon[side, "Double Support"], abs=1e-3
        )
        assert ours["single_support"] * stride / 100 == pytest.approx(
            vicon[side, "Single Support"], abs=1e-3
        )
        assert ours["stride_length"] == pytest.approx(vicon[side, "Stride Length"], abs=0.01)
        assert ours["step_length"] == pytest.approx(vicon[side, "Step Length"], abs=0.01)
        assert ours["speed"] == pytest.approx(vicon[side, "Walking Speed"], abs=0.01)


def test_summary_json_records_filters_peaks_and_sources(sim_out):
    summary = json.loads((sim_out / "summary.json").read_text())
    derivatives = summary["kinematics_derivatives"]
    assert derivatives["method"] == "butterworth"
    assert (derivatives["cutoff_hz"], derivatives["cutoff_source"]) == (20.0, "config")
    assert derivatives["cutoff_hz"] == summary["dynamics"]["filter"]["cutoff_hz"]
    st = summary["spatiotemporal"]
    assert st["units"]["speed"] == "m/s"
    assert st["r"]["mean"]["speed"]["mean"] == pytest.approx(truth_walk()["speed_m_s"], abs=0.03)
    peaks = summary["dynamics"]["peaks"]
    features = {p["feature"] for p in peaks}
    assert "ankle_plantarflexor_moment_peak" in features
    plantarflexor = [p for p in peaks if p["feature"] == "ankle_plantarflexor_moment_peak"]
    assert all(0.5 < p["value_per_kg"] < 2.5 for p in plantarflexor)  # N·m/kg, not N·m
    assert all(e["source"] for e in summary["events_used"])
    assert all(v["source"] for v in summary["subject"].values())
    assert summary["basis_dominance"] and summary["reference_point_hjc_difference"]
    assert summary["versions"]["numpy"] == np.__version__


def test_empty_cells_where_a_value_cannot_exist(sim_out):
    """A foot in swing has no COP: the cell is empty (NaN when read), never 0."""
    grf = pd.read_csv(sim_out / "grf.csv")
    swing = grf["r_grf_y_N"].isna()
    assert swing.any()
    assert grf.loc[swing, "r_cop_x_m"].isna().all()
    assert not (grf["r_cop_x_m"] == 0).any()
    text = (sim_out / "grf.csv").read_text().splitlines()[1:]
    assert any(",," in line for line in text) and not any(",nan" in line for line in text)


@pytest.mark.parametrize(
    "labels",
    [
        ["r", "l", "r"],  # plain labels: one %-format per row
        ["a,b", 'say "x"', "two\nlines"],  # labels the csv module quotes
        ["nancy", "banana", "r"],  # labels holding "nan", which the row format blanks
        ["r", None, "l"],  # a missing label
    ],
)
def test_mixed_table_text_is_the_csv_modules(tmp_path, labels):
    """Reference: Python's csv module writing each cell as its text (floats to 9 significant
    digits, NaN empty, None empty), built by hand in the test; the table writer's text is the
    same, whichever way it writes the rows."""
    import csv

    from pipeline.report.tables import write_csv

    columns = {
        "side": np.array(labels, dtype=object),
        "cycle": np.array([0, 1, 12]),
        "value": np.array([1.0 / 3.0, np.nan, -0.0]),
    }
    write_csv(tmp_path / "t.csv", columns)
    with open(tmp_path / "r.csv", "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(columns)
        for side, cycle, value in zip(*columns.values(), strict=True):
            text = "" if np.isnan(value) else f"{value:.9g}"
            writer.writerow(["" if side is None else side, str(cycle), text])
    assert (tmp_path / "t.csv").read_bytes() == (tmp_path / "r.csv").read_bytes()
