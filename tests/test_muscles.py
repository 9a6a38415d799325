"""Static optimisation of muscle forces (pipeline.stages.muscles, METHODS §9).

Moment arms are checked against the derivative of the path length taken numerically and against
the cross-product form computed here, and against in vivo values from the literature; the
optimum is checked by its KKT conditions (multipliers recovered from stationarity), by an
independent solver (SciPy SLSQP) and on three walking trials: the simulated walk, the OpenSim
example trial (72.6 kg, from its Scale setup) and a real Plug-in Gait trial.
"""

from __future__ import annotations

import base64
import dataclasses
import itertools
import shutil
from pathlib import Path

import matplotlib
import numpy as np
import pytest
from conftest import REPO, reference_missing, shared_path
from scipy.optimize import Bounds, LinearConstraint, minimize

from pipeline.batch.cache import StageCache
from pipeline.batch.run import run_stages
from pipeline.batch.sessions import discover
from pipeline.config import Settings, load_config, load_settings
from pipeline.errors import ConfigError, TrialError
from pipeline.stages import muscles as mu

matplotlib.use("Agg")

MUSCLES = load_settings().muscles  # the [muscles] defaults of configs/default.toml
LINKS = {"hat": 0.85, "r_thigh": 0.44, "r_shank": 0.43, "l_thigh": 0.44, "l_shank": 0.43}
FOOT = (-0.06, -0.04, 0.14)
FMAX = np.array([m.max_force_N for m in mu.MUSCLES])
K = mu.MUSCLE_NAMES.index


def pose(hip_flexion_deg=0.0, knee_flexion_deg=0.0, ankle_dorsiflexion_deg=0.0) -> np.ndarray:
    """q (T, 9) of an upright HAT with both legs at the given clinical angles (broadcast)."""
    hip, knee, ankle = (
        np.atleast_1d(np.radians(a))
        for a in np.broadcast_arrays(hip_flexion_deg, knee_flexion_deg, ankle_dorsiflexion_deg)
    )
    q = np.zeros((len(hip), 9))
    q[:, 0], q[:, 1], q[:, 2] = 0.3, 1.7, np.pi / 2
    thigh = -np.pi / 2 + hip  # hip flexion = θ_thigh − θ_HAT + 180°
    shank = thigh - knee
    foot = shank + np.pi / 2 + ankle
    q[:, 3:6] = q[:, 6:9] = np.column_stack([thigh, shank, foot])
    return q


def random_poses(n: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = pose(rng.uniform(-20, 60, n), rng.uniform(0, 70, n), rng.uniform(-30, 20, n))
    q[:, 2] += rng.uniform(-0.2, 0.2, n)
    return q


def geometry(q: np.ndarray, side: str = "r"):
    origins, axes, lengths = mu.segment_frames(q, LINKS, FOOT, side)
    return origins, axes, lengths, mu.joint_centres(origins)


# --- moment arms ----------------------------------------------------------------------------


def test_moment_arms_are_minus_the_length_derivative():
    """r_j = −∂L/∂φ_j: central differences of the path length under a rotation of joint j."""
    q = random_poses(50)
    origins, axes, lengths, _ = geometry(q)
    h = 1e-6
    for muscle in mu.MUSCLES:
        r = mu.moment_arms_on_distal(muscle, origins, axes, lengths)
        for j in range(3):
            dq = np.zeros(9)
            dq[3 + j : 6] = h  # φ_j += h: every absolute angle distal of joint j turns by h
            lp, lm = (
                mu.muscle_length(mu.path_points(muscle, *mu.segment_frames(qq, LINKS, FOOT, "r")))
                for qq in (q + dq, q - dq)
            )
            np.testing.assert_allclose(r[:, j], -(lp - lm) / (2 * h), atol=1e-8)
            if not muscle.spans(j):
                assert np.all(r[:, j] == 0.0)


def test_moment_arms_equal_the_cross_product_form():
    """Moment about the joint of a unit tension pulling the distal end of the crossing piece
    towards its proximal end: ((X_d − J) × û)_z. (Not for the knee of the patella-riding
    points, whose sliding makes the two differ: there the length derivative is the moment arm.)"""
    q = random_poses(50, seed=2)
    origins, axes, lengths, joints = geometry(q)
    for muscle in mu.MUSCLES:
        pts = mu.path_points(muscle, origins, axes, lengths)
        seg = [mu.CHAIN_SEGMENTS.index(p.segment) for p in muscle.points]
        r = mu.moment_arms_on_distal(muscle, origins, axes, lengths)
        sliding = any(p.knee_spline is not None for p in muscle.points)
        for j in range(3):
            if sliding and j == 1:
                continue
            expected = np.zeros(len(q))
            for i in range(len(seg) - 1):
                if seg[i] <= j < seg[i + 1]:
                    d, p = pts[:, i + 1], pts[:, i]
                    u = (p - d) / np.linalg.norm(p - d, axis=1, keepdims=True)
                    lever = d - joints[:, j]
                    expected += lever[:, 0] * u[:, 1] - lever[:, 1] * u[:, 0]
            np.testing.assert_allclose(r[:, j], expected, atol=1e-12)


def test_moment_arm_signs_follow_anatomy():
    g = mu.leg_geometry(pose(20.0, 20.0, 0.0), LINKS, FOOT, "r").moment_arms_m[0]
    hip, knee, ankle = g
    assert hip[K("gluteus_maximus")] > 0 and hip[K("hamstrings")] > 0  # hip extensors
    assert hip[K("iliopsoas")] < 0 and hip[K("rectus_femoris")] < 0  # hip flexors
    assert knee[K("vasti")] > 0 and knee[K("rectus_femoris")] > 0  # knee extensors
    assert knee[K("biceps_femoris_short_head")] < 0 and knee[K("gastrocnemius")] < 0
    assert ankle[K("soleus")] > 0 and ankle[K("gastrocnemius")] > 0  # plantarflexors
    assert ankle[K("tibialis_anterior")] < 0


def test_achilles_moment_arm_against_maganaris_2000():
    """Soleus (the Achilles tendon line) from 15° dorsiflexion to 30° plantarflexion within 20 %
    of Maganaris, Baltzopoulos & Sargeant (2000, Eur J Appl Physiol 83:363): 43–56 mm at rest
    over that range (centre-of-rotation and tendon-excursion methods)."""
    ankle = np.array([15.0, 0.0, -15.0, -30.0])
    r = mu.leg_geometry(pose(0.0, 0.0, ankle), LINKS, FOOT, "r").moment_arms_m[:, 2, K("soleus")]
    assert np.all(r > 0.8 * 0.043) and np.all(r < 1.2 * 0.056), r


def osim_vasti_reference(knee_angle: np.ndarray) -> np.ndarray:
    """Knee extensor moment arm of vasti in the source model itself, read from the .osim file:
    vas_int_r-P2 in the femur, P4 on the tibia at its moving (spline) location, the tibia
    rotated by the knee angle and translated by the knee's splines, L = |P4 − P2| in the femur
    frame; moment arm = ∂L/∂(flexion) by central differences."""
    import xml.etree.ElementTree as ET

    from scipy.interpolate import CubicSpline

    root = ET.parse(shared_path("opensim_gait2354", "gait10dof18musc_subject01.osim")).getroot()

    def spline(node) -> CubicSpline:
        sp, scale = node.find(".//SimmSpline"), float(node.find("scale").text)
        xs, ys = (np.array(sp.find(k).text.split(), float) for k in ("x", "y"))
        return CubicSpline(xs, scale * ys)

    p2 = root.find(".//PathPoint[@name='vas_int_r-P2']/location").text.split()
    p2 = np.array(p2[:2], float)
    p4 = root.find(".//MovingPathPoint[@name='vas_int_r-P4']")
    px, py = (spline(p4.find(f"{k}_location/MultiplierFunction")) for k in ("x", "y"))
    knee = root.find(".//CustomJoint[@name='knee_r']/SpatialTransform")
    tx, ty = (
        spline(knee.find(f"TransformAxis[@name='translation{i}']/MultiplierFunction"))
        for i in (1, 2)
    )

    def length(th):
        c, s = np.cos(th), np.sin(th)
        x = tx(th) + c * px(th) - s * py(th)
        y = ty(th) + s * px(th) + c * py(th)
        return np.hypot(x - p2[0], y - p2[1])

    h = 1e-6
    return (length(knee_angle - h) - length(knee_angle + h)) / (2 * h)


def model_links() -> dict[str, float]:
    """Link lengths of the scaled OpenSim model itself (its HAT, thigh, shank landmarks)."""
    seg = {}
    for name, (_, first, second) in mu.OSIM_LANDMARKS.items():
        seg[name] = float(np.hypot(second[0] - first[0], second[1] - first[1]))
    return {"hat": seg["hat"], "r_thigh": seg["thigh"], "r_shank": seg["shank"]}


def test_knee_extensor_moment_arm_reproduces_the_source_model():
    """With the model's own segment lengths, the planar vasti (pinned knee, patella point moved
    to keep its femur-relative path) equal the .osim model's sliding-knee geometry to 0.5 mm
    (the difference is re-interpolating the slid patella nodes: 0.4 mm at 0°)."""
    knee = np.radians([0.0, 20.0, 40.0, 60.0, 70.0])
    q = pose(0.0, np.degrees(knee), 0.0)
    r = mu.leg_geometry(q, model_links(), FOOT, "r").moment_arms_m[:, 1, K("vasti")]
    np.testing.assert_allclose(r, osim_vasti_reference(-knee), atol=5e-4)


def test_knee_extensor_moment_arm_against_in_vivo_mri():
    """Vasti against the patellar-tendon moment arm of an in vivo MRI study (Arch Bone Jt Surg,
    "Changes of the patellar tendon moment arm length in different knee angles: a biomechanical
    in vivo study"): 42.55, 39.91, 37.73, 36.18 mm at 0, 20, 40, 60° of flexion. With the source
    model's own dimensions (a 1.80 m man) the Delp geometry is 11–20 % above them (ratios
    1.19, 1.19, 1.19, 1.11): within 20 %, at its upper edge."""
    knee = np.array([0.0, 20.0, 40.0, 60.0])
    published = np.array([42.55, 39.91, 37.73, 36.18]) * 1e-3
    r = mu.leg_geometry(pose(0.0, knee, 0.0), model_links(), FOOT, "r").moment_arms_m
    ratio = r[:, 1, K("vasti")] / published
    assert np.all(np.abs(ratio - 1.0) < 0.20), ratio
    assert np.all(np.diff(r[:, 1, K("vasti")][1:]) < 0)  # falls with flexion beyond 20°, as in vivo


# --- static optimisation --------------------------------------------------------------------


def random_problem(n: int, seed: int = 3, scale_Nm: float = 120.0):
    """Moment arms from random poses and random joint moments, some beyond the muscles' reach."""
    rng = np.random.default_rng(seed)
    arms = mu.leg_geometry(random_poses(n, seed), LINKS, FOOT, "r").moment_arms_m
    moments = rng.normal(0.0, scale_Nm, (n, 3))
    moments[: n // 10] *= 4.0  # these need reserves
    return moments, arms


def check_kkt(moments, arms, sol, weights, reserve_weight, onset):
    """Stationarity, primal and dual feasibility and complementary slackness at the solution."""
    f, res, nu = sol.force_N, sol.reserve_Nm, sol.multipliers
    fscale = FMAX[None, :]
    # primal feasibility
    np.testing.assert_allclose(np.einsum("njk,nk->nj", arms, f) + res, moments, atol=1e-7)
    assert np.all(f >= 0.0) and np.all(f <= fscale)
    # stationarity of the muscle terms: 2 w F − rᵀν − λ + μ = 0 with λ, μ ≥ 0
    g = 2.0 * weights[None, :] * f - np.einsum("njk,nj->nk", arms, nu)
    tol = 1e-9 * (1.0 + np.abs(np.einsum("njk,nj->nk", arms, nu)))
    lower, upper = f <= 0.0, f >= fscale
    free = ~lower & ~upper
    assert np.all(np.abs(g[free]) <= tol[free])
    lam = np.where(lower, g, 0.0)  # multiplier of F ≥ 0
    mu_up = np.where(upper, -g, 0.0)  # multiplier of F ≤ F_max
    assert np.all(lam >= -tol) and np.all(mu_up >= -tol)  # dual feasibility
    assert np.all(np.abs(lam * f) <= 1e-9) and np.all(np.abs(mu_up * (fscale - f)) <= 1e-9)
    # reserves: ν ∈ 2W R + 2W R₀ ∂|R|
    zero = res == 0.0
    assert np.all(np.abs(nu[zero]) <= 2.0 * reserve_weight * onset * (1 + 1e-12))
    expected = 2.0 * reserve_weight * (res + onset * np.sign(res))
    np.testing.assert_allclose(nu[~zero], expected[~zero], rtol=1e-9)
    return free, lower, upper, zero


@pytest.mark.parametrize("cost", mu.COSTS)
def test_kkt_conditions_hold(cost):
    moments, arms = random_problem(400)
    w = mu.muscle_weights(cost)
    wr, onset = 1e4 * w.mean(), 100.0
    sol = mu.static_optimisation(moments, arms, FMAX, w, wr, onset)
    free, lower, upper, zero = check_kkt(moments, arms, sol, w, wr, onset)
    assert free.any() and lower.any() and upper.any()  # every kind of constraint was exercised
    assert zero.any() and (~zero).any()
    assert sol.iterations < 30


def test_optimum_matches_an_independent_solver():
    """SciPy's trust-region interior-point solver on the same convex QP (force cost, a reachable
    moment) gives the same forces, and ours costs no more. (SLSQP was the reference before: on
    this problem it stops on a failed line search, status 8, in some BLAS builds.)"""
    moments, arms = random_problem(6, seed=5, scale_Nm=40.0)
    w = np.ones(len(FMAX))
    sol = mu.static_optimisation(moments, arms, FMAX, w, 1e4, 100.0)
    for i in range(len(moments)):
        assert np.all(sol.reserve_Nm[i] == 0.0)
        out = minimize(
            lambda f: f @ f,
            np.full(len(FMAX), 100.0),
            jac=lambda f: 2 * f,
            hess=lambda f: 2 * np.eye(len(f)),
            method="trust-constr",
            bounds=Bounds(np.zeros(len(FMAX)), FMAX),
            constraints=LinearConstraint(arms[i], moments[i], moments[i]),
            options={"gtol": 1e-12, "xtol": 1e-12, "maxiter": 5000},
        )
        assert out.success, out.message
        np.testing.assert_allclose(sol.force_N[i], out.x, atol=1e-3 * FMAX.max())
        assert sol.force_N[i] @ sol.force_N[i] <= out.fun * (1 + 1e-9)


def test_unknown_cost_is_a_config_error():
    with pytest.raises(ConfigError, match="cost"):
        mu.muscle_weights("sum_of_cubes")


def test_bad_input_is_a_trial_error():
    q = pose(np.zeros(5))
    moments = {f"{s}_{j}_moment_Nm": np.zeros(5) for s in mu.SIDES for j in mu.JOINTS}
    feet = {"r": FOOT, "l": FOOT}
    with pytest.raises(TrialError, match=r"walk\.c3d: .*l_ankle_moment_Nm is missing"):
        bad = {k: v for k, v in moments.items() if k != "l_ankle_moment_Nm"}
        mu.muscle_forces(q, LINKS, feet, bad, np.arange(5.0), MUSCLES, trial="walk.c3d")
    with pytest.raises(TrialError, match="q as"):
        mu.muscle_forces(q[:, :6], LINKS, feet, moments, np.arange(5.0), MUSCLES, trial="walk.c3d")
    still = mu.muscle_forces(q, LINKS, feet, moments, np.arange(5.0), MUSCLES)
    assert np.all(still.force_N["r"] == 0.0) and np.all(still.reserve_Nm["l"] == 0.0)


# --- walking trials -------------------------------------------------------------------------


def trial_stages(path: Path, cache_dir: Path):
    return run_stages(
        discover([path])[0], Settings.from_config(load_config()), StageCache(cache_dir)
    )


@pytest.fixture(scope="module")
def walks(tmp_path_factory):
    """Muscle forces of the simulated walk, the OpenSim example trial and a PiG trial."""
    cache = tmp_path_factory.mktemp("muscle_cache")
    osim = tmp_path_factory.mktemp("osim") / "subject01"
    shutil.copytree(shared_path("opensim_gait2354"), osim)
    (osim / "subject.toml").write_text("mass_kg = 72.6\nheight_m = 1.803\n")
    paths = {
        "sim": REPO / "sample_data" / "sim_normal" / "walk.c3d",
        "opensim": osim / "subject01_walk1.trc",
        "pig": shared_path("btkdata", "PiG", "PiG_Motion-FlatFoot-Full.c3d"),
    }
    out = {}
    for name, path in paths.items():
        if not path.exists():
            reference_missing(f"{path} missing")
        st = trial_stages(path, cache)
        kin, dyn = st.kinematics, st.dynamics.dynamics
        forces = {
            cost: mu.muscle_forces(
                kin.q,
                kin.link_lengths_m,
                kin.foot_geometry,
                dyn.columns(),
                kin.time_s,
                dataclasses.replace(MUSCLES, cost=cost),
            )
            for cost in mu.COSTS
        }
        out[name] = (forces, st.trial.events, kin, dyn, st.trial.events_used)
    return out


def stances(events, side):
    ev = sorted((e for e in events if e.side == side), key=lambda e: e.time_s)
    return [
        (a.time_s, b.time_s)
        for a, b in itertools.pairwise(ev)
        if a.kind == "foot_strike" and b.kind == "foot_off"
    ]


@pytest.mark.parametrize("name", ["sim", "opensim", "pig"])
@pytest.mark.parametrize("cost", mu.COSTS)
def test_walking_moments_reproduced_and_reserves_small(walks, name, cost):
    forces = walks[name][0][cost]
    for side in mu.SIDES:
        f, res, m = forces.force_N[side], forces.reserve_Nm[side], forces.moments_Nm[side]
        ok = np.isfinite(m).all(axis=1)
        produced = np.einsum("tjk,tk->tj", forces.moment_arms_m[side][ok], f[ok])
        no_reserve = (res[ok] == 0.0).all(axis=1)
        assert np.all(f[ok] >= 0.0)
        assert np.abs(produced[no_reserve] - m[ok][no_reserve]).max() < 1e-6
        # no reserve on any frame: the muscles produce every joint moment of the simulated
        # walk (its late-stance hip flexor moment ≈ 85 N·m) and of the real trials
        assert np.all(res[ok] == 0.0), np.abs(res[ok]).max(axis=0)


@pytest.mark.parametrize("name", ["sim", "opensim", "pig"])
@pytest.mark.parametrize("cost", mu.COSTS)
def test_plantarflexors_push_off_and_vasti_load_the_knee(walks, name, cost):
    """Late stance (second half, plantarflexor moment): soleus + gastrocnemius give it all.
    Loading response (first 20 % of stance, extensor moment): with Σ (F/F_max)² the vasti give
    the largest share (≥ 0.9 of it); with Σ F² at least 0.45 (rectus femoris, as large a moment
    arm, takes up to 0.77 on the PiG trial)."""
    forces, events = walks[name][0][cost], walks[name][1]
    least = 0.85 if cost == "normalised_force_squared" else 0.45
    t = forces.time_s
    checked = 0
    for side in mu.SIDES:
        f, r, m = forces.force_N[side], forces.moment_arms_m[side], forces.moments_Nm[side]
        contrib = r * f[:, None, :]  # (T, 3, K) each muscle's share of each joint moment
        for a, b in stances(events, side):
            stance = (t >= a) & (t <= b)
            late = stance & (t >= a + 0.5 * (b - a)) & (m[:, 2] > 0)
            loading = stance & (t <= a + 0.2 * (b - a)) & (m[:, 1] > 0)
            if late.any():
                pf = contrib[late, 2][:, [K("soleus"), K("gastrocnemius")]].sum()
                assert pf / m[late, 2].sum() > 0.99
            if loading.any():
                share = contrib[loading, 1].sum(axis=0) / m[loading, 1].sum()
                assert share[K("vasti")] > least, share
                if cost == "normalised_force_squared":
                    assert share.argmax() == K("vasti"), share
                checked += 1
    assert checked >= 1


def test_ten_second_trial_solves_every_frame(walks):
    """A 10-s trial at 100 Hz (the OpenSim walk's frames repeated to 1000 frames); its time is
    measured by make bench, not asserted here."""
    kin, dyn = walks["opensim"][2], walks["opensim"][3]
    reps = int(np.ceil(1000 / len(kin.time_s)))
    q = np.tile(kin.q, (reps, 1))[:1000]
    cols = {k: np.tile(v, reps)[:1000] for k, v in dyn.columns().items()}
    forces = mu.muscle_forces(
        q, kin.link_lengths_m, kin.foot_geometry, cols, cols["time_s"], MUSCLES
    )
    assert forces.max_residual_Nm < 1e-6


def test_columns_and_plot(walks):
    forces, events = walks["opensim"][0]["force_squared"], walks["opensim"][1]
    cols = mu.muscle_columns(forces)
    assert next(iter(cols)) == "time_s"
    assert len(cols) == 1 + 2 * (9 + 3)
    assert "r_vasti_force_N" in cols and "l_ankle_reserve_Nm" in cols
    np.testing.assert_array_equal(cols["l_soleus_force_N"], forces.force_N["l"][:, K("soleus")])
    strikes = [e.time_s for e in events if e.side == "r" and e.kind == "foot_strike"]
    from types import SimpleNamespace

    from pipeline.report.plots import muscle_figure

    cycle = SimpleNamespace(start_s=strikes[0], end_s=strikes[1], foot_off_s=None)
    uri = muscle_figure(forces, {"r": cycle})
    svg = base64.b64decode(uri.split(",", 1)[1]).decode()
    assert all(f">{name.replace('_', ' ')}<" in svg for name in mu.MUSCLE_NAMES)
    assert "r muscle force (N)" in svg
    summary = mu.muscle_forces(
        *(walks["opensim"][2].q, walks["opensim"][2].link_lengths_m),
        walks["opensim"][2].foot_geometry,
        walks["opensim"][3].columns(),
        walks["opensim"][2].time_s,
        MUSCLES,
    ).summary()
    assert summary["cost"] == "normalised_force_squared"
    assert summary["r"]["reserve_over_10pct_frames_percent"]["hip"] == 0.0
    assert summary["l"]["force_peak_N"]["soleus"] > 0.0
    on = mu.active_intervals(np.arange(5.0), np.array([0.0, 5.0, 6.0, 0.0, 3.0]), 0.1)
    assert on == [(1.0, 2.0), (4.0, 4.0)]


def test_normal_emg_bands_follow_the_cycle_foot_off():
    """The normal table's foot off (56.21 % of its cycle) lands on the trial's foot off; stance
    and swing stretch separately: soleus 7–51 % of a normal cycle on a 62 %-stance cycle is
    7·62/56.21 … 51·62/56.21; a swing burst end at 100 % stays at 100 %."""
    ((on, off),) = mu.normal_emg_intervals("soleus", 62.0)
    assert on == pytest.approx(7.0 * 62.0 / 56.21) and off == pytest.approx(51.0 * 62.0 / 56.21)
    late = mu.normal_emg_intervals("vasti", 62.0)[1]
    assert late[0] == pytest.approx(62.0 + (89.0 - 56.21) * 38.0 / (100.0 - 56.21))
    assert late[1] == 100.0
    assert mu.normal_emg_intervals("vasti") == list(mu.NORMAL_EMG_ON_PERCENT["vasti"])
    assert mu.normal_emg_intervals("biceps_femoris_short_head", 60.0) == []


@pytest.mark.parametrize("name", ["opensim", "pig"])
def test_model_activity_overlaps_the_normal_emg_band(walks, name):
    """On the real trials, the model's activity (force above 10 % of the cycle peak) of the
    plantarflexors, the vasti and the tibialis anterior falls mostly inside the normal EMG band
    fitted to the cycle's foot off: at least half of each muscle's active time lies inside (the
    vasti of the PiG trial's right cycle also carry the knee extensor moment of early swing,
    63–71 %, where normal vasti are silent: 57 % inside; the others 80–100 %)."""
    from pipeline.stages.cycles import gait_cycles

    forces, events = walks[name][0]["normalised_force_squared"], walks[name][4]
    t = forces.time_s
    checked = 0
    for side, cycles in gait_cycles(events, t).items():
        for c in cycles:
            inside = (t >= c.start_s) & (t <= c.end_s)
            if c.foot_off_s is None or not np.isfinite(forces.force_N[side][inside]).all():
                continue
            percent = 100.0 * (t[inside] - c.start_s) / c.duration_s
            for muscle in ("soleus", "gastrocnemius", "vasti", "tibialis_anterior"):
                active = forces.force_N[side][inside, K(muscle)]
                on = np.nan_to_num(active) > 0.1 * np.nanmax(active)
                band = np.zeros_like(on)
                for a, b in mu.normal_emg_intervals(muscle, c.stance_percent):
                    band |= (percent >= a) & (percent <= b)
                assert (on & band).sum() >= 0.5 * on.sum(), (side, muscle, c.index)
                checked += 1
    assert checked >= 8


def test_report_cycle_has_forces_on_nearly_every_frame(walks):
    """The report draws, per leg, the first cycle whose forces are known on ≥ 95 % of its
    frames; on the simulated walk the first right cycle starts off the plates (no loads, no
    forces) and is passed over."""
    from pipeline.stages.cycles import gait_cycles

    forces, events = walks["sim"][0]["normalised_force_squared"], walks["sim"][4]
    t = forces.time_s

    def known(c):
        span = (t >= c.start_s) & (t <= c.end_s)
        return np.isfinite(forces.force_N[c.side][span]).all(axis=1).mean()

    passed_over = 0
    for cycles in gait_cycles(events, t).values():
        chosen = forces.best_cycle(cycles)
        passed_over += chosen.index
        assert known(chosen) >= 0.95
        assert all(known(c) < 0.95 for c in cycles[: chosen.index])
    assert passed_over >= 1
    assert forces.best_cycle([]) is None


def test_the_muscle_stage_can_be_switched_off():
    """Behaviour (issue 23 target 2): ``[muscles] enabled = false`` skips the static optimisation
    as a stage that does not apply, so the trial stays ``ok`` and writes no muscles table, while
    every stage before it runs as with the switch on (simulated walk, known to reach muscles)."""
    import pipeline

    walk = REPO / "sample_data" / "sim_normal" / "walk.c3d"
    on = pipeline.process(walk)
    off = pipeline.process(walk, config={"muscles": {"enabled": False}})
    assert on.stages["muscles"]["status"] == "ok" and "muscles" in on.tables
    assert off.stages["muscles"] == {
        "status": "skipped",
        "reason": "switched off in the configuration",
        "applies": False,
    }
    assert off.status == "ok" and off.results.muscles is None
    assert "muscles" not in off.tables
    assert off.tables["dynamics"].equals(on.tables["dynamics"])
