"""The report's defects of issue 20 item 4: one sourced spatiotemporal norm (Schwartz et al. 2008,
METHODS §11, §18)."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from conftest import shared_path

from pipeline.model import normative
from pipeline.report import html
from pipeline.stages.spatiotemporal import PARAMETERS

SOURCED = {"stance", "swing", "initial_double_support", "double_support"}


def _package_events() -> dict[tuple[str, str], tuple[float, float]]:
    return {
        (row["event"], row["speed"]): (float(row["mean"]), float(row["sd"]))
        for row in normative._rows(normative.SCHWARTZ_2008_EVENTS)
    }


def test_package_cycle_events_are_the_shared_spreadsheet_in_percent():
    """Independent reference: the shared export of Schwartz 2008's spreadsheet (fractions, SDs
    stored negative, PROVENANCE.md) gives the package file's percent values."""
    with shared_path("normative", "schwartz2008_cycle_events.csv").open(encoding="utf-8") as f:
        rows = list(csv.reader(f))
    classes = [c for c in rows[0][1:] if c]
    package = _package_events()
    n = 0
    for row in rows[2:]:
        event = row[0].split("[")[0].strip().lower().replace(" ", "_")
        for i, speed in enumerate(classes):
            mean, sd = package[(event, speed)]
            assert mean == pytest.approx(100 * float(row[1 + 2 * i]), abs=1e-9)
            assert sd == pytest.approx(100 * abs(float(row[2 + 2 * i])), abs=1e-9)
            n += 1
    assert n == len(package) == 20


@pytest.mark.parametrize("speed", list(normative.speed_classes()))
def test_double_support_is_the_sum_of_the_two_double_support_phases(speed):
    """Analytic (the cycle's phase order): double support = opposite foot off + (ipsilateral foot
    off - opposite foot contact), within the spreadsheet's rounding to 1 % of the cycle."""
    e = {event: mean for (event, s), (mean, _) in _package_events().items() if s == speed}
    initial = e["opposite_foot_off"]
    terminal = e["ipsilateral_foot_off"] - e["opposite_foot_contact"]
    assert e["double_support"] == pytest.approx(initial + terminal, abs=1.5)
    norms = normative.spatiotemporal_norms(speed)
    assert norms["stance"][0] + norms["swing"][0] == pytest.approx(100.0)


def _table(values: dict[str, float]) -> dict:
    stats = {
        name: {"mean": values.get(name), "sd": None, "n": 2 if name in values else 0}
        for name in PARAMETERS
    }
    return {side: {"mean": stats} for side in ("r", "l")}


FREE = {"speed_class": "Free", "leg_length_m": 0.9, "source": normative.SOURCE}


def test_only_sourced_parameters_get_a_norm_and_a_flag():
    """Analytic: at the Free class only stance, swing, double support and the dimensionless
    speed carry a norm; a stride length and cadence far from any adult's are never shaded (no
    sourced norm); stance 59 % is within 2 SD of Free's 59 ± 2 %, 70 % is shaded."""
    rows = html._spatiotemporal_rows(
        _table({"stride_length": 0.5, "cadence": 200.0, "speed": 1.09, "stance": 59.0}), FREE
    )
    by_name = {row["name"]: row for row in rows}
    normed = {name for name, row in by_name.items() if row["normal"] is not None}
    assert normed == {n.replace("_", " ") for n in SOURCED} | {"dimensionless speed"}
    assert not by_name["stride length"]["r"]["outside"]
    assert not by_name["cadence"]["r"]["outside"]
    assert not by_name["stance"]["r"]["outside"]
    assert by_name["dimensionless speed"]["r"]["mean"] == pytest.approx(
        normative.dimensionless_speed(1.09, 0.9)
    )
    shaded = html._spatiotemporal_rows(_table({"stance": 70.0}), FREE)
    assert next(r for r in shaded if r["name"] == "stance")["r"]["outside"]


def test_no_speed_class_means_no_norm_at_all():
    """Without a speed class (no leg length, or not level walking) no row has a norm or a flag."""
    rows = html._spatiotemporal_rows(
        _table({"stance": 90.0, "speed": 3.0}), {"reason": "no leg length"}
    )
    assert all(row["normal"] is None for row in rows)
    assert not any(row[side]["outside"] for row in rows for side in ("r", "l"))
    assert "dimensionless speed" not in {row["name"] for row in rows}


def _dynamics_with_unknown_points(unknown_fraction: dict[str, float]):
    """Analytic dynamics: every moment and power a half sine over a 1 s cycle (1 N·m/kg or W/kg
    at its peak, 70 kg), its first ``unknown_fraction[side]`` of the points NaN (a plate's load
    below its threshold at contact)."""
    from types import SimpleNamespace

    from pipeline.stages.normative import NORMATIVE_PEAKS

    t = np.arange(0.0, 2.0, 0.01)
    columns: dict[str, np.ndarray] = {}
    for side, fraction in unknown_fraction.items():
        for column, *_ in NORMATIVE_PEAKS.values():
            values = 70.0 * np.sin(2 * np.pi * t)
            values[(t >= 0.5) & (t < 0.5 + fraction)] = np.nan
            columns[f"{side}_{column}"] = values
    events = [
        SimpleNamespace(side=side, kind="foot_strike", time_s=time)
        for side in unknown_fraction
        for time in (0.5, 1.5)
    ]
    return SimpleNamespace(time_s=t, body_mass_kg=70.0, **columns), events


def test_a_cycle_with_moments_on_most_of_its_points_gives_its_peaks():
    """Analytic: a cycle whose moments are unknown on its first 3 % (FlatFoot-Full's right side,
    issue 20) gives every peak; one unknown on half its points gives none."""
    from pipeline.stages.normative import NORMATIVE_PEAKS, normative_peaks

    dynamics, events = _dynamics_with_unknown_points({"r": 0.03, "l": 0.5})
    rows = normative_peaks(dynamics, events)
    assert {row["feature"] for row in rows if row["side"] == "r"} == set(NORMATIVE_PEAKS)
    assert not [row for row in rows if row["side"] == "l"]
    assert all(np.isfinite(row["value_per_kg"]) for row in rows)


def test_residual_panel_shows_its_unit_the_whole_curve_and_the_guidance():
    """Analytic: a residual peaking at 89.7 % body weight (issue 20) lies inside the panel's y
    range, the y label (% body weight) lies inside the figure, and the 5 % guidance line is
    drawn."""
    from pipeline.report import plots

    t = np.linspace(0.0, 2.0, 201)
    hat = 89.7 * np.sin(np.pi * t / 2.0) ** 2
    figure = plots._cached(plots._ResidualFigure)
    figure.draw(t, hat, 0.5 * hat)
    low, high = figure.ax.get_ylim()
    assert low <= 0.0 and high >= 89.7 * 1.05
    figure.fig.canvas.draw()
    label = figure.ax.yaxis.label
    assert label.get_text() == "% body weight"
    box = label.get_window_extent()
    assert box.x0 >= 0.0 and box.x1 <= figure.fig.bbox.width
    guidance = [line for line in figure.ax.lines if set(line.get_ydata()) == {5.0}]
    assert guidance


@pytest.mark.parametrize(
    ("note", "kind"),
    [
        (
            "force plate 2: channel 8 does not exist (the file has 6) (plate skipped)",
            "plate_rejected",
        ),
        ("force plate 1: force channel unit 'V' read as N", "plate_note"),
        (
            "force plate 3: channels give the load on the plate; sign reversed to the reaction",
            "plate_note",
        ),
    ],
)
def test_only_a_plate_left_out_is_labelled_rejected(note, kind):
    """Convention (DESIGN's quality log): ``plate_rejected`` names a plate that was not used; a
    note on a plate in use (a unit read, a sign reversed) is not a rejection. Messages as the
    shared ezc3d/btk files give them."""
    from pipeline.stages import ingest

    assert ingest._plate_note_kind(note) == kind
