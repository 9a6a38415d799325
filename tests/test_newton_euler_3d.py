"""3-D Newton–Euler kinetics of the Plug-in Gait lower body (issue 22 item 3, METHODS §17).

References: analytic cases (a mass-less leg under a known ground load, where every joint
moment is a cross product; a rigid leg swung about a fixed hip, whose hip moment is I θ̈ plus
the weight's moment), and Vicon's own Plug-in Gait outputs stored in the btkdata/PiG motion
files (``*HipMoment`` … N·mm/kg, ``*Power`` W/kg, ``*Force`` N/kg), computed here from Vicon's
own segment frames (its bone outputs PELO/PELA/PELL/PELP, LFEO…), so that the comparison tests
the kinetics alone, with our plate stage's loads, assignment and stance.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import opensim_inverse_dynamics, reference_module, shared_path

from pipeline.config import Settings, load_config
from pipeline.errors import TrialError
from pipeline.io.c3d import read_c3d
from pipeline.model.centres import JointCentres
from pipeline.model.contacts import trial_contacts
from pipeline.model.inertia_3d import SegmentInertia3D, plug_in_gait_segments
from pipeline.model.segments import SegmentFrame
from pipeline.model.trial import FootLoad
from pipeline.stages import signals
from pipeline.stages.ingest import load_trial
from pipeline.stages.newton_euler_3d import (
    kinetics_3d_missing,
    newton_euler_3d,
    trial_kinetics_3d,
)

G = 9.80665
UP = np.array([0.0, 0.0, 1.0])
RATE = 100.0
PIG_WALKS = ("PiG_Motion-FlatFoot-Full", "PiG_Motion-FlatFoot-Hole", "PiG_Motion3_FF")
JOINT_LABELS = {"hip": "Hip", "knee": "Knee", "ankle": "Ankle"}

# issue 22's targets (METHODS §17): stance moments within 0.05 N·m/kg RMS and r ≥ 0.98 where
# Vicon's component has signal (SD over stance ≥ 0.05 N·m/kg), powers within 0.1 W/kg RMS, both
# sides low-passed at one cutoff.
MOMENT_RMS, MOMENT_R, SIGNAL_SD, POWER_RMS = 0.05, 0.98, 0.05, 0.1
COMPARE_HZ = 10.0  # the one cutoff of the comparison (METHODS §17: 6–10 Hz)


# --- analytic cases ----------------------------------------------------------------------------

#: Foot axes of Plug-in Gait for a foot pointing along +x: x up, y left, z from the toe back.
FOOT_AXES = np.column_stack([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


def standing_leg(n: int, lateral: float):
    """Still, upright leg frames and centres, hip at (0, lateral, 0.9) m (lateral < 0: right)."""
    hip, knee, ankle = (np.tile([0.0, lateral, h], (n, 1)) for h in (0.9, 0.5, 0.1))
    toe = np.tile([0.15, lateral, 0.05], (n, 1))
    eye = np.tile(np.eye(3), (n, 1, 1))
    frames = {"femur": SegmentFrame(knee, eye), "tibia": SegmentFrame(ankle, eye)}
    frames["foot"] = SegmentFrame(toe, np.tile(FOOT_AXES, (n, 1, 1)))
    return frames, (hip, knee, ankle, toe)


def two_legs(n: int = 60):
    frames, points = {}, {}
    for side, lateral in (("r", -0.1), ("l", 0.1)):
        leg, points[side] = standing_leg(n, lateral)
        frames |= {f"{side}_{seg}": frame for seg, frame in leg.items()}
    frames["pelvis"] = SegmentFrame(np.zeros((n, 3)), np.tile(np.eye(3), (n, 1, 1)))
    centres = JointCentres(
        time_s=np.arange(n) / RATE,
        **{f"{s}_{j}": points[s][k] for s in "rl" for k, j in enumerate(("hjc", "kjc", "ajc"))},
        head_top=np.full((n, 3), np.nan),
        toe={s: points[s][3] for s in "rl"},
    )
    return frames, centres


def foot_load(n: int, force, cop, free=(0.0, 0.0, 0.0)) -> FootLoad:
    return FootLoad(
        force_N=np.tile(np.asarray(force, dtype=float), (n, 1)),
        cop_m=np.tile(np.asarray(cop, dtype=float), (n, 1)),
        free_moment_Nm=np.tile(np.asarray(free, dtype=float), (n, 1)),
        contact=np.ones(n, dtype=bool),
        source="analytic",
    )


def massless() -> dict[str, SegmentInertia3D]:
    return {seg: SegmentInertia3D(0.0, 0.5, (0.0, 0.0, 0.0)) for seg in ("foot", "tibia", "femur")}


def still_kinetics(loads: dict[str, FootLoad]):
    frames, centres = two_legs()
    return newton_euler_3d(frames, centres, loads, 70.0, UP, RATE, 10.0, segments=massless())


def test_ground_reaction_ahead_of_the_joints_gives_pig_sagittal_signs():
    """Analytic: mass-less still leg, 700 N vertical GRF 0.1 m ahead of every joint centre of
    each leg. The internal moments resist the GRF's moments: ankle plantarflexor 70 N·m,
    knee flexor 70 N·m (X = −70, extensor +), hip extensor 70 N·m (DESIGN §3 signs)."""
    loads = {s: foot_load(60, (0, 0, 700.0), (0.1, y, 0.0)) for s, y in (("r", -0.1), ("l", 0.1))}
    kin = still_kinetics(loads)
    for side in "rl":
        assert kin.moment_Nm[f"{side}_ankle"][:, 0] == pytest.approx(np.full(60, 70.0))
        assert kin.moment_Nm[f"{side}_knee"][:, 0] == pytest.approx(np.full(60, -70.0))
        assert kin.moment_Nm[f"{side}_hip"][:, 0] == pytest.approx(np.full(60, 70.0))
        for joint in ("ankle", "knee", "hip"):  # nothing in the other planes
            assert kin.moment_Nm[f"{side}_{joint}"][:, 1:] == pytest.approx(np.zeros((60, 2)))


def test_medial_ground_reaction_gives_abductor_moments_on_both_sides():
    """Analytic: the vertical GRF 5 cm medial of each leg's joints (towards the other leg) is an
    external adduction (varus) and inversion load; the internal moment is abductor at hip and
    knee and evertor at the ankle, Y = +35 N·m on both sides (left mirrored)."""
    loads = {s: foot_load(60, (0, 0, 700.0), (0.0, y, 0.0)) for s, y in (("r", -0.05), ("l", 0.05))}
    kin = still_kinetics(loads)
    for side in "rl":
        for joint in ("ankle", "knee", "hip"):
            m = kin.moment_Nm[f"{side}_{joint}"]
            assert m[:, 1] == pytest.approx(np.full(60, 35.0)), (side, joint)
            assert m[:, [0, 2]] == pytest.approx(np.zeros((60, 2)))


def test_free_moment_turning_the_toes_in_is_resisted_by_external_rotators():
    """Analytic: a 5 N·m free moment turning each foot's toes inwards (about +z for the right
    foot, −z for the left) must be met by an internal external-rotator moment, Z = +5 N·m at
    ankle, knee and hip of both sides (the mass-less chain passes it up unchanged)."""
    loads = {
        s: foot_load(60, (0, 0, 700.0), (0.0, y, 0.0), (0, 0, tz))
        for s, y, tz in (("r", -0.1, 5.0), ("l", 0.1, -5.0))
    }
    kin = still_kinetics(loads)
    for side in "rl":
        for joint in ("ankle", "knee", "hip"):
            assert kin.moment_Nm[f"{side}_{joint}"][:, 2] == pytest.approx(np.full(60, 5.0))


def test_joint_forces_follow_plug_in_gaits_axes():
    """Analytic, Vicon's FAQ on Plug-in Gait forces: in the distal segment's frame, the ankle's
    X like the vertical GRF (+700 N), the knee's and hip's Z negative in compression (−700 N);
    not mirrored: a GRF towards +y (left) is +Y on both sides."""
    loads = {
        s: foot_load(60, (0, 50.0, 700.0), (0.0, y, 0.0)) for s, y in (("r", -0.1), ("l", 0.1))
    }
    kin = still_kinetics(loads)
    for side in "rl":
        assert kin.force_N[f"{side}_ankle"][:, 0] == pytest.approx(np.full(60, 700.0))
        assert kin.force_N[f"{side}_ankle"][:, 1] == pytest.approx(np.full(60, -50.0))
        for joint in ("knee", "hip"):
            assert kin.force_N[f"{side}_{joint}"][:, 2] == pytest.approx(np.full(60, -700.0))
            assert kin.force_N[f"{side}_{joint}"][:, 1] == pytest.approx(np.full(60, -50.0))


def swinging_leg(n: int, amplitude: float, freq_hz: float):
    """A rigid right leg rotating about its fixed hip about the lab's y axis, θ = A sin 2πft
    (hip, knee and ankle locked), with its analytic geometry and angular acceleration."""
    t = np.arange(n) / RATE
    theta = amplitude * np.sin(2 * np.pi * freq_hz * t)
    theta_dd = -((2 * np.pi * freq_hz) ** 2) * theta
    c, s = np.cos(theta), np.sin(theta)
    rot = np.zeros((n, 3, 3))
    rot[:, 0, 0], rot[:, 0, 2], rot[:, 1, 1], rot[:, 2, 0], rot[:, 2, 2] = c, s, 1.0, -s, c
    hip = np.array([0.0, -0.1, 0.9])

    def place(local):
        return hip + np.einsum("tij,j->ti", rot, np.asarray(local, dtype=float))

    knee, ankle, toe = place([0, 0, -0.4]), place([0, 0, -0.8]), place([0.15, 0, -0.85])
    return t, theta_dd, rot, (np.tile(hip, (n, 1)), knee, ankle, toe)


def test_swinging_leg_hip_moment_is_inertia_times_acceleration_plus_weight():
    """Analytic: rigid leg swung about a fixed hip in the sagittal plane with no ground load.
    Hip moment about y (Plug-in Gait X, extensor +: θ > 0 swings the foot backwards) =
    Σ (I_yy + m d²) θ̈ − Σ ((c − h) × m g)_y; the hip force is Σ m (a_c − g). Tolerance: the
    issue's 0.05 N·m/kg RMS for the moment; 1 % of the weight for the force."""
    n, mass = 400, 70.0
    t, theta_dd, rot, (hip, knee, ankle, toe) = swinging_leg(n, 0.5, 1.0)
    foot_rot = rot @ FOOT_AXES
    frames, centres = two_legs(n)
    frames |= {
        "r_femur": SegmentFrame(knee, rot),
        "r_tibia": SegmentFrame(ankle, rot),
        "r_foot": SegmentFrame(toe, foot_rot),
    }
    centres = dataclasses.replace(
        centres, r_hjc=hip, r_kjc=knee, r_ajc=ankle, toe={"r": toe, "l": centres.toe["l"]}
    )
    kin = newton_euler_3d(frames, centres, {}, mass, UP, RATE, 20.0)
    params = plug_in_gait_segments()
    g = np.array([0.0, 0.0, -G])
    moment = np.zeros(n)
    force = np.zeros((n, 3))
    omega2 = ((2 * np.pi) * 0.5 * np.cos(2 * np.pi * t)) ** 2
    for seg, (a, b) in {"femur": (hip, knee), "tibia": (knee, ankle), "foot": (ankle, toe)}.items():
        p = params[seg]
        m = p.mass_fraction * mass
        length = float(np.linalg.norm(b[0] - a[0]))
        com = a + p.com_fraction * (b - a)
        d = com - hip
        i_yy = p.inertia_kg_m2(mass, length)[1]  # y of femur, tibia and foot is the lab's y
        moment += (i_yy + m * (d[:, 0] ** 2 + d[:, 2] ** 2)) * theta_dd - m * np.cross(d, g)[:, 1]
        # a_c of a point at d from a fixed axis: α × d − ω² d (d ⟂ axis)
        tangential = np.cross(np.column_stack([np.zeros(n), theta_dd, np.zeros(n)]), d)
        force += m * (tangential - omega2[:, None] * d - g)
    inner = slice(50, n - 50)
    ours = kin.moment_Nm["r_hip"][inner, 0]
    assert np.sqrt(np.mean((ours - moment[inner]) ** 2)) / mass < MOMENT_RMS
    assert np.abs(kin.force_lab_N["r_hip"][inner] - force[inner]).max() < 0.01 * mass * G


def test_unmeasured_contact_leaves_that_leg_unknown():
    """A foot on the ground (contact mask) without a measured load has no knowable joint loads:
    NaN for that leg, the other leg computed (as the planar dynamics)."""
    frames, centres = two_legs()
    loads = {"r": foot_load(60, (0, 0, 700.0), (0.1, -0.1, 0.0))}
    contact = {"r": np.ones(60, dtype=bool), "l": np.ones(60, dtype=bool)}
    kin = newton_euler_3d(frames, centres, loads, 70.0, UP, RATE, 10.0, contact=contact)
    assert np.isnan(kin.moment_Nm["l_knee"]).all()
    assert np.isfinite(kin.moment_Nm["r_knee"]).all()


def test_dynamics_3d_columns_follow_the_output_contract():
    """DESIGN §4: ``r_hip_moment_x_Nm`` … (x, y, z per joint), ``r_hip_power_3d_W``, forces;
    every per-frame column with its unit, of the trial's length."""
    kin = still_kinetics({"r": foot_load(60, (0, 0, 700.0), (0.1, -0.1, 0.0))})
    columns = kin.columns()
    assert next(iter(columns)) == "time_s"
    for side in "rl":
        for joint in ("hip", "knee", "ankle"):
            for axis in "xyz":
                assert f"{side}_{joint}_moment_{axis}_Nm" in columns
                assert f"{side}_{joint}_force_3d_{axis}_N" in columns
            assert f"{side}_{joint}_power_3d_W" in columns
    assert {len(v) for v in columns.values()} == {60}


def test_missing_mass_or_segment_is_a_reason_not_a_traceback():
    """Bad input: a trial without a body mass, or without a leg segment's frame, gets one line
    saying so; the trial function raises it as a TrialError naming the file."""
    config = Settings.from_config(load_config())
    trial = load_trial(shared_path("btkdata", "PiG", "PiG_Motion3_FF.c3d"), config)
    frames, _ = two_legs(trial.n_frames)
    assert kinetics_3d_missing(trial, frames) == ""
    no_mass = dataclasses.replace(trial, subject={})
    assert "body mass" in kinetics_3d_missing(no_mass, frames)
    partial = {k: v for k, v in frames.items() if k != "l_tibia"}
    assert "l tibia" in kinetics_3d_missing(trial, partial)
    with pytest.raises(TrialError, match=r"PiG_Motion3_FF\.c3d.*body mass"):
        trial_kinetics_3d(no_mass, None, frames, 10.0)


# --- Vicon's Plug-in Gait outputs --------------------------------------------------------------


def vicon_frames(c3d) -> dict[str, SegmentFrame]:
    """Segment frames from Vicon's bone outputs: origin ``*O``, axes towards ``*A`` (x),
    ``*L`` (y) and ``*P`` (z), mm → m (the kinematics of the 3-D model, Vicon's own)."""
    xyz = c3d.points * c3d.point_scale_m

    def point(label: str) -> np.ndarray:
        return xyz[:, c3d.labels.index(label)]

    frames = {}
    for name, bone in (
        ("pelvis", "PEL"),
        *(
            (f"{s}_{seg}", S + b)
            for s, S in (("r", "R"), ("l", "L"))
            for seg, b in (("femur", "FE"), ("tibia", "TI"), ("foot", "FO"))
        ),
    ):
        origin = point(bone + "O")
        axes = np.stack([point(bone + a) - origin for a in "ALP"], axis=-1)
        frames[name] = SegmentFrame(origin, axes / np.linalg.norm(axes, axis=1, keepdims=True))
    return frames


def vicon_centres(c3d, time_s: np.ndarray) -> JointCentres:
    """Vicon's joint centres: hip ``*FEP``, knee ``*FEO``, ankle ``*TIO``; toe the TOE marker."""
    xyz = c3d.points * c3d.point_scale_m

    def point(label: str) -> np.ndarray:
        return xyz[:, c3d.labels.index(label)]

    return JointCentres(
        time_s=time_s,
        **{
            f"{s}_{j}": point(S + b)
            for s, S in (("r", "R"), ("l", "L"))
            for j, b in (("hjc", "FEP"), ("kjc", "FEO"), ("ajc", "TIO"))
        },
        head_top=np.full((len(time_s), 3), np.nan),
        toe={s: point(S + "TOE") for s, S in (("r", "R"), ("l", "L"))},
    )


def vicon_output(c3d, label: str) -> np.ndarray:
    """A Plug-in Gait output (T, 3) as stored (the moments N·mm/kg, powers W/kg, forces N/kg)."""
    return c3d.points[:, c3d.labels.index(label)].astype(float)


@pytest.fixture(scope="module", params=PIG_WALKS)
def pig_walk(request):
    """(name, our kinetics from Vicon's frames at the comparison cutoff, the C3D, the trial)."""
    path = shared_path("btkdata", "PiG", f"{request.param}.c3d")
    trial = load_trial(path, Settings.from_config(load_config()))
    c3d = read_c3d(path)
    kin = trial_kinetics_3d(trial, vicon_centres(c3d, trial.time_s), vicon_frames(c3d), COMPARE_HZ)
    return request.param, kin, c3d, trial


def smoothed(x: np.ndarray, rate_hz: float) -> np.ndarray:
    return signals.butterworth(x, rate_hz, COMPARE_HZ, 2).x


def r_and_rms(ours: np.ndarray, theirs: np.ndarray) -> tuple[float, float]:
    ok = np.isfinite(ours) & np.isfinite(theirs)
    return (
        float(np.corrcoef(ours[ok], theirs[ok])[0, 1]),
        float(np.sqrt(np.mean((ours[ok] - theirs[ok]) ** 2))),
    )


def vicon_kinetics_misses(trial, c3d, moment_of, power_of, mass: float) -> tuple[list[str], int]:
    """The components that miss issue 22's targets against Plug-in Gait's stored ``*Moment``
    (N·mm/kg) and ``*Power`` (W/kg) over each foot's stance on a valid plate, both low-passed
    at :data:`COMPARE_HZ`: each moment component within 0.05 N·m/kg RMS and, where Vicon's has
    signal (SD ≥ 0.05 N·m/kg), r ≥ 0.98; the total power (Vicon's Z) within 0.1 W/kg RMS.
    ``moment_of(side, joint)`` is our (T, 3) moment in N·m, ``power_of(side, joint)`` our (T,)
    power in W. Returns the misses and the number of moment components checked."""
    rate = trial.point_rate_hz
    failures, checked = [], 0
    for side, S in (("r", "R"), ("l", "L")):
        if side not in trial.feet or trial.feet[side].contact.sum() < 20:
            continue  # FlatFoot-Hole: the right foot's plate carries both feet
        stance = trial.feet[side].contact
        for joint, J in JOINT_LABELS.items():
            ours = smoothed(moment_of(side, joint) / mass, rate)
            theirs = smoothed(vicon_output(c3d, f"{S}{J}Moment") / 1e3, rate)
            for k, axis in enumerate("XYZ"):
                r, rms = r_and_rms(ours[stance, k], theirs[stance, k])
                signal = np.nanstd(theirs[stance, k]) >= SIGNAL_SD
                checked += 1
                if rms > MOMENT_RMS or (signal and r < MOMENT_R):
                    failures.append(f"{S}{J}Moment {axis}: r {r:.3f}, RMS {rms:.3f} N·m/kg")
            power = smoothed(power_of(side, joint) / mass, rate)
            vicon_power = smoothed(vicon_output(c3d, f"{S}{J}Power")[:, 2], rate)
            _, rms = r_and_rms(power[stance], vicon_power[stance])
            if rms > POWER_RMS:
                failures.append(f"{S}{J}Power Z: RMS {rms:.3f} W/kg")
    return failures, checked


@pytest.mark.shared
def test_stance_moments_and_powers_match_vicon(pig_walk):
    """Vicon reference (issue 22 must-show): our kinetics on Vicon's own segment frames and
    joint centres, with our plates' loads per foot, against Plug-in Gait's stored moments and
    powers over each foot's stance on a valid plate, both low-passed at 10 Hz (the segment
    kinematics too). Each moment component within 0.05 N·m/kg RMS and, where Vicon's has
    signal (SD ≥ 0.05 N·m/kg), r ≥ 0.98; the total power (Vicon's Z) within 0.1 W/kg RMS.

    Measured (lowest r / highest RMS N·m/kg over the components with signal; power RMS
    W/kg), right then left: FlatFoot-Full hip 0.991 / 0.028, 0.997 / 0.025; knee 0.997 /
    0.010, 0.998 / 0.011; ankle 1.000 / 0.007, 0.999 / 0.006; powers 0.031-0.054;
    FlatFoot-Hole (left only: the right foot's plate carries both feet) hip 0.994 / 0.035,
    knee 0.998 / 0.021, ankle 0.999 / 0.022, powers 0.014-0.040; Motion3_FF hip 0.999 /
    0.020, 0.998 / 0.026; knee 0.996 / 0.010, 0.999 / 0.013; ankle 0.998 / 0.010, 0.999 /
    0.012; powers 0.047-0.068. The components without signal (knee and ankle Z, ankle Y of
    FlatFoot-Full): RMS ≤ 0.003."""
    name, kin, c3d, trial = pig_walk
    failures, checked = vicon_kinetics_misses(
        trial,
        c3d,
        lambda side, joint: kin.moment_Nm[f"{side}_{joint}"],
        lambda side, joint: kin.power_W[f"{side}_{joint}"],
        kin.body_mass_kg,
    )
    assert checked >= 9, f"{name}: too few stances on valid plates"
    assert not failures, f"{name}: " + "; ".join(failures)


@pytest.mark.shared
def test_stance_joint_forces_match_vicon(pig_walk):
    """Vicon reference: the joint forces (N/kg) in the distal segment's frame with Plug-in
    Gait's signs, over stance on the plates. The issue sets no target for forces: each
    component's shape is held to the moments' r ≥ 0.98. Measured: r ≥ 0.994 on every
    component of every file, RMS 0.004-0.090 N/kg (largest: FlatFoot-Hole hip X)."""
    name, kin, c3d, trial = pig_walk
    rate = trial.point_rate_hz
    for side, S in (("r", "R"), ("l", "L")):
        if side not in trial.feet or trial.feet[side].contact.sum() < 20:
            continue
        stance = trial.feet[side].contact
        for joint, J in JOINT_LABELS.items():
            ours = smoothed(kin.force_N[f"{side}_{joint}"] / kin.body_mass_kg, rate)
            theirs = smoothed(vicon_output(c3d, f"{S}{J}Force"), rate)
            for k in range(3):
                r, _ = r_and_rms(ours[stance, k], theirs[stance, k])
                assert r >= MOMENT_R, (name, side, joint, "XYZ"[k], r)


@pytest.mark.shared
def test_vicon_swing_moments_follow_pig_radii_of_gyration(pig_walk):
    """Vicon reference, the segment parameters: in swing (no contact by the events) a joint
    moment is the segments' inertia and weight alone. Plug-in Gait's radii (Dempster's about
    the proximal end, ρ_prox, used about the COM; pipeline.model.inertia_3d) bring the knee's
    sagittal moment closer to Vicon's than Dempster's ρ_cm do, on every file (measured RMS
    N·m/kg, right knee, ρ_prox vs ρ_cm: FlatFoot-Full 0.017 vs 0.066, FlatFoot-Hole 0.013 vs
    0.062, Motion3_FF 0.012 vs 0.080)."""
    name, kin, c3d, trial = pig_walk
    swing = ~trial_contacts(trial)["r"]
    theirs = smoothed(vicon_output(c3d, "RKneeMoment") / 1e3, trial.point_rate_hz)[:, 0]
    pig = plug_in_gait_segments()
    dempster_cm = {
        seg: dataclasses.replace(p, radii_of_gyration=(rho, rho, 0.0))
        for (seg, p), rho in zip(pig.items(), (0.475, 0.302, 0.323), strict=True)
    }
    other = newton_euler_3d(
        vicon_frames(c3d),
        vicon_centres(c3d, trial.time_s),
        trial.feet,
        kin.body_mass_kg,
        trial.axes.vertical,
        trial.point_rate_hz,
        COMPARE_HZ,
        segments=dempster_cm,
        contact=trial_contacts(trial),
    )
    rms = {}
    for label, result in (("pig", kin), ("cm", other)):
        ours = smoothed(result.moment_Nm["r_knee"] / kin.body_mass_kg, trial.point_rate_hz)[:, 0]
        rms[label] = r_and_rms(ours[swing], theirs[swing])[1]
    assert rms["pig"] < rms["cm"], (name, rms)


# --- OpenSim's 3-D inverse dynamics on the OpenSim example trial -------------------------------

OPENSIM_BODIES = ("pelvis", "femur", "tibia", "talus", "calcn", "toes")
#: OpenSim coordinate of each joint's flexion and the sign that turns its generalized force
#: into Plug-in Gait's X (hip_flexion and ankle_angle are + in flexion and dorsiflexion,
#: knee_angle + in extension: the model's coordinate definitions).
OPENSIM_FLEXION = {
    "hip": ("hip_flexion", -1.0),
    "knee": ("knee_angle", 1.0),
    "ankle": ("ankle_angle", -1.0),
}
OPENSIM_HZ = 6.0  # the cutoff of OpenSim's ID coordinates, of our kinematics and of both moments


def opensim_poses(osim, model_path, ik) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Origin (T, 3) and rotation (T, 3, 3) in ground of every body of a scaled OpenSim model
    posed at each row of an IK coordinates table (degrees for rotations)."""
    model = osim.Model(str(model_path))
    state = model.initSystem()
    coordinates = model.getCoordinateSet()
    names = [f"{b}_{s}" for b in OPENSIM_BODIES[1:] for s in "rl"] + ["pelvis"]
    origins = {b: [] for b in names}
    rotations = {b: [] for b in names}
    for _, row in ik.iterrows():
        for i in range(coordinates.getSize()):
            c = coordinates.get(i)
            value = float(row[c.getName()])
            rotational = c.getMotionType() == osim.Coordinate.Rotational
            c.setValue(state, np.radians(value) if rotational else value, False)
        model.realizePosition(state)
        for b in names:
            pose = model.getBodySet().get(b).getTransformInGround(state)
            origins[b].append([pose.p().get(k) for k in range(3)])
            rotations[b].append([[pose.R().get(i, j) for j in range(3)] for i in range(3)])
    return {b: (np.array(origins[b]), np.array(rotations[b])) for b in names}


def opensim_frames(poses, time_s):
    """Plug-in Gait-named frames and joint centres from OpenSim's bodies (x forward, y up, z
    right): femur, tibia, pelvis (x, −z, y); foot from the calcaneus (y, −z, −x: up, left, from
    the toes back). Hip, knee and ankle at the femur, tibia and talus origins (the joints'
    child frames), the toe at the toes' origin (the MTP joint)."""

    def pig(rotation, foot=False):
        x, y, z = (rotation[:, :, k] for k in range(3))
        return np.stack((y, -z, -x) if foot else (x, -z, y), axis=-1)

    frames = {"pelvis": SegmentFrame(poses["pelvis"][0], pig(poses["pelvis"][1]))}
    for s in "rl":
        frames[f"{s}_femur"] = SegmentFrame(poses[f"tibia_{s}"][0], pig(poses[f"femur_{s}"][1]))
        frames[f"{s}_tibia"] = SegmentFrame(poses[f"talus_{s}"][0], pig(poses[f"tibia_{s}"][1]))
        frames[f"{s}_foot"] = SegmentFrame(poses[f"toes_{s}"][0], pig(poses[f"calcn_{s}"][1], True))
    centres = JointCentres(
        time_s=time_s,
        **{
            f"{s}_{j}": poses[f"{b}_{s}"][0]
            for s in "rl"
            for j, b in (("hjc", "femur"), ("kjc", "tibia"), ("ajc", "talus"))
        },
        head_top=np.full((len(time_s), 3), np.nan),
        toe={s: poses[f"toes_{s}"][0] for s in "rl"},
    )
    return frames, centres


@pytest.mark.shared
def test_opensim_walk_sagittal_moments_follow_opensim_inverse_dynamics(tmp_path):
    """OpenSim reference (issue 22 must-show, r ≥ 0.95): OpenSim 4's InverseDynamicsTool on the
    gait2354 model scaled to subject01, its IK coordinates and the GRF our pipeline exports
    (opensim/grf.mot, external_loads.xml), against our 3-D kinetics of the same trial (mass 72.6
    kg, OpenSim's scale setup) with our plate loads per foot. Our segment frames here are
    OpenSim's own bodies posed by its IK, renamed to Plug-in Gait's axes (the 3-D model's
    frames for this cluster-marker trial are the kinematics' work): the test isolates the
    kinetics, as the Vicon tests do with Vicon's bones; our segment parameters stay Dempster's.
    Both moments and the coordinates low-passed at 6 Hz; over every frame both exist.
    Measured r (RMS N·m/kg), right / left: hip 0.979 (0.066) / 0.987 (0.053), knee 0.992
    (0.053) / 0.992 (0.048), ankle 1.000 (0.024) / 0.999 (0.021)."""
    import types

    from pipeline.io.mot import read_mot
    from pipeline.model.trial import Sourced
    from pipeline.report.opensim import write_opensim

    osim = reference_module("opensim")
    folder = shared_path("opensim_gait2354")
    trial = load_trial(folder / "subject01_walk1.trc", Settings.from_config(load_config()))
    trial.subject["mass_kg"] = Sourced(72.6, "OpenSim scale setup")
    exported = write_opensim(tmp_path, types.SimpleNamespace(trial=trial, centres=None), tables={})
    assert "external_loads.xml" in exported
    ik_path = folder / "subject01_walk1_ik_gait2354.mot"
    reference = opensim_inverse_dynamics(
        folder / "subject01_simbody.osim",
        ik_path,
        tmp_path / "external_loads.xml",
        (trial.time_s[0], trial.time_s[-1]),
        tmp_path,
        OPENSIM_HZ,
    )
    ik, _ = read_mot(ik_path)
    np.testing.assert_allclose(ik["time"].to_numpy(), trial.time_s, atol=1e-6)
    frames, centres = opensim_frames(
        opensim_poses(osim, folder / "subject01_simbody.osim", ik), trial.time_s
    )
    kin = trial_kinetics_3d(trial, centres, frames, OPENSIM_HZ)
    for side in "rl":
        for joint, (coordinate, sign) in OPENSIM_FLEXION.items():
            ours = signals.butterworth(
                kin.moment_Nm[f"{side}_{joint}"][:, 0], trial.point_rate_hz, OPENSIM_HZ, 2
            ).x
            theirs = sign * np.interp(
                trial.time_s,
                reference["time"].to_numpy(),
                reference[f"{coordinate}_{side}_moment"].to_numpy(),
            )
            r, rms = r_and_rms(ours, theirs)
            assert r >= 0.95, (side, joint, r, rms / kin.body_mass_kg)
