"""The controller comparison (micromacro.studies.controller_comparison, ``micromacro compare
--controllers``): each row's values against an independent reading of its run, the lowest stable
rate against the spectral radius on both sides of it, the baselines' rest state against the
plant's own dynamics, and the command's table, JSON and one-line errors.

The runs are fig3a with 5 kg m^2 of rotor inertia on every joint (docs/hardware.md: then the
paper's gains hold at 1 kHz with one sample of delay), on the case's plant, with a short settle."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from micromacro.cli import main
from micromacro.exceptions import ParameterError, ScenarioError
from micromacro.results.status import Status
from micromacro.simulation.plant import Plant
from micromacro.studies import controller_comparison as cc
from micromacro.studies import rates

KINDS = ["paper", "pd", "lqr"]
ARMATURE = {"armature": 5.0}  # [kg m^2] on every rigid joint
SETTLE = 0.3  # [s] after the motion


@pytest.fixture(scope="module")
def bench():
    """The setup and its rows, computed once (about 10 s)."""
    s = cc.setup("fig3a", KINDS, plant="case", settle=SETTLE, values=ARMATURE)
    return s, {kind: cc.row(s, kind) for kind in KINDS}


def test_every_run_of_the_bench_ends_ok_at_1_khz_with_one_sample_of_delay(bench):
    s, rows = bench
    assert (s.rate_hz, s.delay_samples, s.delay_s) == (1000.0, 1, 1e-3)
    for kind, r in rows.items():
        assert r["status"] == Status.OK, (kind, r["message"])
        assert r["result"].t[-1] == pytest.approx(s.motion_time + SETTLE)
        assert r["result"].metadata.get("control_rate_hz", 1000.0) == 1000.0


def test_the_table_has_the_columns_and_one_line_per_controller(bench):
    _, rows = bench
    lines = cc.table(list(rows.values())).splitlines()
    head = [c.strip() for c in lines[0].strip("|").split("|")]
    assert head == [
        "controller",
        "status",
        "path error at the start [m]",
        "peak path error [m]",
        "final path error [m]",
        "peak macro-tip deviation [m]",
        "peak macro tip from reference [m]",
        "settle time [s]",
        "peak macro torque [N m]",
        "peak micro torque [N m]",
        "spectral radius at the rate",
        "lowest stable rate [Hz]",
    ]
    assert lines[1] == "|" + "---|" * len(head)
    assert len(lines) == 2 + len(KINDS)
    for line, kind in zip(lines[2:], KINDS, strict=True):
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert len(cells) == len(head) and cells[:2] == [kind, "ok"]
        assert float(cells[3]) == pytest.approx(rows[kind]["peak_error_m"], rel=1e-2)
    several = cc.table([*rows.values(), {**rows["pd"], "case": "other"}]).splitlines()
    assert several[0].startswith("| case | controller |")


def test_a_failed_row_shows_its_status_and_time_and_dashes():
    r = {"case": "c", "controller": "pd", "status": "diverged", "time_s": 0.0123, "settle_s": 2.0}
    r |= {key: None for key, _, _ in cc.COLUMNS} | {"lowest_stable_rate_hz": math.inf, "spectral_radius": 4.5}
    cells = [c.strip() for c in cc.table([r]).splitlines()[2].strip("|").split("|")]
    assert cells[:3] == ["pd", "diverged at 0.0123 s", "-"]
    assert cells[-2:] == ["4.5000", "unstable"]
    ok = {**r, "status": "ok", "time_s": None}
    assert cc.table([ok]).splitlines()[2].split("|")[8].strip() == "> 2"  # ended outside the band
    unbuilt = {**r, "status": "error", "time_s": None, "message": "the damping baseline cannot be built: why"}
    lines = cc.table([r, unbuilt]).splitlines()
    assert lines[-2:] == ["", "- pd: the damping baseline cannot be built: why"]  # the diverged one: no note
    assert len(cc.table([r, unbuilt], notes=False).splitlines()) == 4


def test_the_paper_row_equals_the_runs_own_measurements(bench):
    """The row reads the recorded frames and the path; the constraint controller's result has
    its own delta, macro tip, straight-link macro tip and reference macro tip (collected by a
    Pinocchio pass per sample; without gravity the reference's is the rigid one): they agree to
    round-off."""
    _, rows = bench
    r = rows["paper"]
    res = r["result"]
    assert r["start_error_m"] == pytest.approx(res.error[0], rel=1e-9, abs=1e-12)
    assert r["peak_error_m"] == pytest.approx(res.error.max(), rel=1e-9, abs=1e-12)
    assert r["final_error_m"] == pytest.approx(res.error[-1], rel=1e-9, abs=1e-12)
    assert r["peak_macro_deviation_m"] == pytest.approx(res.macro_deviation.max(), rel=1e-9)
    off = np.linalg.norm(res.macro_tip - res.reference_macro_tip, axis=1).max()
    assert r["peak_macro_tip_from_reference_m"] == pytest.approx(off, rel=1e-9)
    peak = np.abs(res.tau).max(axis=0)
    assert r["peak_torque"] == pytest.approx(peak.tolist(), rel=1e-12)
    assert r["peak_macro_torque_nm"] == pytest.approx(np.abs(res.U).max(), rel=1e-12)
    assert r["peak_micro_torque_nm"] == pytest.approx(np.abs(res.C).max(), rel=1e-12)


@pytest.mark.parametrize("kind", ["pd", "lqr"])
def test_a_baseline_row_against_its_run_read_here(bench, kind):
    """The path error from the end-effector and the path evaluated point by point, the macro tip
    from the robots' own forward kinematics (the plant's with its links straight, the nominal arm
    at the reference configuration), the settle time by a scan: to 1e-9."""
    s, rows = bench
    r = rows[kind]
    res = r["result"]
    axes = list(s.paper.ax)
    err = np.array([np.linalg.norm((e - s.paper.path.position(t))[axes]) for t, e in zip(res.t, res.ee, strict=True)])
    assert r["start_error_m"] == pytest.approx(err[0], rel=1e-12, abs=1e-15)
    assert r["peak_error_m"] == pytest.approx(err.max(), rel=1e-12)
    assert r["final_error_m"] == pytest.approx(err[-1], rel=1e-12)
    tip, nr = s.paper.macro_tip_frame, s.plant.n_rigid
    deviation, from_reference = [], []
    for t, q in zip(res.t, res.q, strict=True):
        actual = s.plant.end_effector_position(q, frame=tip)
        straight = np.concatenate([q[:nr], np.zeros(q.size - nr)])
        deviation.append(np.linalg.norm(actual - s.plant.end_effector_position(straight, frame=tip)))
        q_ref = s.paper.reference.configuration(float(t))
        from_reference.append(np.linalg.norm(actual - s.nominal.end_effector_position(q_ref, frame=tip)))
    assert r["peak_macro_deviation_m"] == pytest.approx(max(deviation), rel=1e-9)
    assert r["peak_macro_tip_from_reference_m"] == pytest.approx(max(from_reference), rel=1e-9)
    inside = [t for t, e in zip(res.t, err, strict=True) if t >= s.motion_time and e >= s.tolerance]
    expected = None if inside and inside[-1] == res.t[-1] else 0.0
    assert (r["settle_time_s"] is None) == (expected is None)
    assert r["peak_torque"] == pytest.approx(np.abs(res.U).max(axis=0).tolist(), rel=1e-12)


def test_settle_time_of_an_exponential_decay():
    """e(t) = e^-(t - 1) from the end of the motion at 1 s enters 1e-3 at ln(1000) s after it."""
    t = np.linspace(0.0, 10.0, 100001)  # [s] 1e-4 s apart
    e = np.where(t < 1.0, 1.0, np.exp(-(t - 1.0)))
    assert cc.settle_time(t, e, 1.0, 1e-3) == pytest.approx(math.log(1000.0), abs=2e-4)
    assert cc.settle_time(t, e, 1.0, 2.0) == 0.0  # inside the band from the end of the motion on
    assert cc.settle_time(t, e, 1.0, 1e-6) is None  # still outside at the end


@pytest.mark.parametrize("kind", KINDS)
def test_the_lowest_stable_rate_is_where_the_spectral_radius_crosses_one(bench, kind):
    """Just below the reported rate (0.99 x) the sampled loop with one sample of delay has a
    spectral radius above 1, just above it (1.01 x) below 1; the row's radius is the one at
    the run's rate."""
    s, rows = bench
    lin = cc.linearised(s, kind)
    limit = rows[kind]["lowest_stable_rate_hz"]
    assert 10.0 < limit < 1e6
    assert rates.spectral_radius(lin, 0.99 * limit, 1.0) > 1.0
    assert rates.spectral_radius(lin, 1.01 * limit, 1.0) < 1.0
    assert rows[kind]["spectral_radius"] == pytest.approx(rates.spectral_radius(lin, s.rate_hz, 1.0), rel=1e-12)
    assert rows[kind]["spectral_radius"] < 1.0  # the runs at 1 kHz are stable (above)
    poles = np.linalg.eigvals(lin.closed)
    assert rows[kind]["fastest_pole_1_per_s"] == pytest.approx(poles.real.min(), rel=1e-9)
    right = rows[kind]["rightmost_pole_1_per_s"]
    assert right[0] == pytest.approx(poles.real.max(), rel=1e-9) and right[0] < 0.0 and right[1] >= 0.0


@pytest.mark.parametrize("kind", ["pd", "lqr"])
def test_a_baselines_linearisation_is_the_closed_loops_central_differences(bench, kind):
    """A + B K at the rest state equals central differences of x' = f(x, c(t, x)) there (the
    plant's and the controller's calc), to 1e-5 of its largest entry."""
    s, _ = bench
    lin = cc.linearised(s, kind)
    controller, plant = s.baselines[kind], Plant(s.plant)
    pdata, cdata = plant.create_data(), controller.create_data()
    t = float(s.paper.reference.times[0]) - cc.REST_BEFORE

    def f(x):
        return plant.calc(pdata, x, np.array(controller.calc(cdata, t, x))).copy()

    jac = np.empty_like(lin.closed)
    for i in range(lin.x0.size):
        h = 1e-6 * max(1.0, abs(lin.x0[i]))
        dx = np.zeros_like(lin.x0)
        dx[i] = h
        jac[:, i] = (f(lin.x0 + dx) - f(lin.x0 - dx)) / (2 * h)
    assert np.abs(lin.closed - jac).max() <= 1e-5 * np.abs(jac).max()


def test_a_baselines_start_is_at_rest_under_gravity():
    """fig6a's plant (gravity, 13 kg payload against the model's 10 kg): the joint PD, which has
    no gravity compensation, and the strain-rate damping, which has the nominal's, rest at their
    start states: the plant's accelerations vanish there (the torque balance to 1e-9 of the
    gravity torques) and a continuous run from there stays put (rates below 1e-7)."""
    s = cc.setup("fig6a", ["pd", "damping"], plant="case")
    t_rest = float(s.paper.reference.times[0]) - cc.REST_BEFORE
    n = s.plant.nq
    model = Plant(s.plant)
    for kind, controller in s.baselines.items():
        x0 = cc.start_state(s, controller)
        assert np.all(x0[n:] == 0.0), kind
        tau = np.array(controller.calc(controller.create_data(), t_rest, x0))
        qdd = model.calc(model.create_data(), x0, tau)[n:]
        balance = s.plant.mass_matrix(x0[:n]) @ qdd
        assert np.abs(balance).max() <= 1e-9 * np.abs(s.plant.gravity_vector(x0[:n])).max(), kind
        from micromacro import simulate

        stay = simulate(s.plant, controller, t0=t_rest, t_final=t_rest + 0.2, x0=x0, output_dt=0.05, method="Radau")
        assert np.abs(stay.v).max() < 1e-7, kind
    pd_rest = cc.start_state(s, s.baselines["pd"])[: s.plant.n_rigid]
    q_ref = s.paper.reference.configuration(t_rest)[: s.plant.n_rigid]
    assert np.abs(pd_rest - q_ref).max() > 1e-2  # the PD sags: it holds gravity with its error


def test_the_paper_out_of_reach_in_its_compensation_on_the_converged_plant():
    """fig6a on the converged plant with the paper's 1-mode model: the compensation procedure
    leaves the micro arm's reach (docs/converged-plant.md, t = 2.17 s); the row says so."""
    r = cc.compare_controllers("fig6a", ["paper"], plant="converged")[0]
    assert r["status"] == Status.OUT_OF_REACH
    assert r["message"].startswith("in the compensation procedure (delta_st+delta_ss)")
    assert r["time_s"] == pytest.approx(2.17, abs=0.02)
    assert r["result"] is None and r["peak_error_m"] is None


def test_a_baseline_that_cannot_be_built_gets_a_row_saying_why():
    """With micromacro design's 1 kHz gains for fig3a (macro PD 4 1/s^2, 0.5 1/s) the strain-rate
    feedback cannot reach its damping ratio of 0.5 (StrainRateDamping refuses): an ``error`` row
    with the design's message, no run and no stability, and the other rows as usual."""
    gains = {"kp": 400.0, "kv": 40.0, "macro_kp": 4.0, "macro_kd": 0.5}
    rows = cc.compare_controllers("fig3a", ["damping", "pd"], plant="case", settle=0.1, values=gains)
    damping, pd = rows
    assert damping["status"] == Status.ERROR and damping["result"] is None
    assert damping["message"].startswith("the damping baseline cannot be built: link 'link1'")
    assert damping["lowest_stable_rate_hz"] is None and damping["stability_message"].startswith("link 'link1'")
    assert pd["status"] == Status.OK and pd["values"] == gains


def test_the_controllers_model_and_plant_options():
    sc = cc.scenario("fig6a", plant="converged", nominal_modes=2, nominal_shape="clamped-mass")
    assert sc.value("plant", "structure") == "converged"
    assert cc.model_name(sc.nominal_robot()) == "2 clamped-mass modes per link"
    assert cc.model_name(cc.scenario("fig3a", plant="case").nominal_robot()) == "1 clamped-free mode per link"


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: cc.check_kinds(["paper", "foo"]), r"unknown controller 'foo'; valid: paper, pd, computed-torque"),
        (lambda: cc.check_kinds([]), "no controller to compare"),
        (lambda: cc.scenario("fig3a", plant="stiff"), r"unknown plant 'stiff'; valid: case, converged"),
        (lambda: cc.scenario("fig3a", nominal_shape="bent"), "nominal shape must be one of"),
        (lambda: cc.scenario("fig3a", nominal_modes=0), "nominal modes must be an integer >= 1"),
        (lambda: cc.scenario("fig3a", values={"rate_hz": 5.0}), "rate_hz is not a parameter of the comparison"),
        (lambda: cc.scenario("free-response"), "needs a case of the paper's controller"),
        (lambda: cc.setup("fig3a", rate_hz=0.0), r"rate_hz must be a finite number > 0 \[Hz\]"),
        (lambda: cc.setup("fig3a", delay_samples=0.5), "delay_samples must be a whole number >= 0"),
        (lambda: cc.setup("fig3a", settle=-1.0), r"settle must be a finite number > 0 \[s\]"),
    ],
)
def test_bad_inputs_are_one_line_errors_naming_them(call, match):
    with pytest.raises(ParameterError, match=match) as e:
        call()
    assert "\n" not in str(e.value)


def test_an_unknown_case_names_the_available_ones():
    with pytest.raises(ScenarioError, match=r"unknown case 'nosuch'; available: .*fig3a"):
        cc.scenario("nosuch")


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--controllers", "paper,foo", "fig3a"], "unknown controller 'foo'; valid: paper, pd, computed-torque"),
        (["--controllers", "pd"], "--controllers needs a CASE"),
        (["--plant", "case", "fig3a"], "--plant is an option of --controllers"),
        (["--controllers", "pd", "--sweep", "d", "fig3a"], "--controllers and --sweep"),
        (["--controllers", "pd", "--set", "armature", "fig3a"], "--set 'armature': give NAME=VALUE"),
    ],
)
def test_the_command_refuses_bad_input_in_one_line_with_exit_2(argv, match, capsys):
    assert main(["compare", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("micromacro compare: error: ")
    assert match in err


def test_the_command_prints_json_rows_and_writes_the_plot(tmp_path, capsys):
    """``--json``: one object with a row per controller (no run arrays), the statuses as the
    library's; ``--out``: the case's PNG. Exit 1: a run that did not end ok (the PD diverges at
    1 kHz without rotor inertia)."""
    argv = ["compare", "--controllers", "pd,lqr", "fig3a", "--plant", "case", "--settle", "0.1"]
    code = main([*argv, "--json", "--out", str(tmp_path)])
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert code == 1
    assert [r["controller"] for r in rows] == ["pd", "lqr"]
    assert [r["status"] for r in rows] == ["diverged", "ok"]
    assert rows[0]["time_s"] > 0 and rows[0]["peak_error_m"] is None
    assert rows[1]["peak_error_m"] > 0 and rows[1]["lowest_stable_rate_hz"] < 1000.0
    assert all("result" not in r and "trace" not in r and r["plant"] == "case" for r in rows)
    png = tmp_path / "fig3a-controllers.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
