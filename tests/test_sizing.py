"""``micromacro.model.sizing`` and ``micromacro flexify --frequency``: the EI that gives a link a
target first locked natural frequency, against Euler-Bernoulli theory (tests/conftest.py: the
clamped-free root beta_1 L = 1.8751..., and the frequency equation of a beam carrying a tip mass),
and the sqrt(EI) scaling it rests on checked in the model itself."""

from __future__ import annotations

import shlex
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from conftest import CANTILEVER_LAMBDAS, cantilever_urdf, tip_roots

from micromacro.cli import main
from micromacro.exceptions import LinkNotFound, ParameterError
from micromacro.model.robot import load_robot
from micromacro.model.sizing import ei_for_frequency, locked_frequencies

RHO, LENGTH = 2.0, 1.0  # [kg/m], [m]: the conftest cantilever


def theory_ei(frequency_hz: float, lam: float, rho: float = RHO, length: float = LENGTH) -> float:
    """Euler-Bernoulli: omega = lam^2 sqrt(EI / (rho L^4)), so EI = omega^2 rho L^4 / lam^4 [N m^2]."""
    return (2.0 * np.pi * frequency_hz) ** 2 * rho * length**4 / lam**4


@pytest.mark.parametrize(
    ("tip_mass", "shape"),
    [(0.0, "clamped-free"), (1.0, "clamped-mass"), (4.0, "clamped-mass")],
    ids=["no-tip-mass", "tip-mass-half-the-beam", "tip-mass-twice-the-beam"],
)
def test_ei_for_frequency_matches_euler_bernoulli(write_urdf, tip_mass, shape):
    """A uniform cantilever with / without a tip mass (no rotary inertia): the EI for 5 Hz within
    0.1 % of the theory's (the model's 32 segments: its discretisation error is below that)."""
    path = write_urdf(cantilever_urdf(EI=100.0, segments=32, tip_mass=tip_mass, shape=shape))
    robot = load_robot(path, gravity=False)
    ei = ei_for_frequency(robot, "beam", 5.0)
    lam = CANTILEVER_LAMBDAS[0] if tip_mass == 0.0 else tip_roots(1, tip_mass / (RHO * LENGTH), 0.0)[0]
    assert ei == pytest.approx(theory_ei(5.0, lam), rel=1e-3)
    if tip_mass == 0.0:
        assert lam == pytest.approx(1.8751040687, rel=1e-10)  # the textbook root


@pytest.mark.parametrize("segments", [8, 32])
def test_the_frequency_scales_as_sqrt_ei_exactly_in_the_model(write_urdf, segments):
    """The sizing's premise, in the model itself: a robot rebuilt at the computed EI has the target
    frequency (to rounding), whatever the trial EI and the segments."""
    for trial in (1.0, 100.0, 5e4):
        path = write_urdf(cantilever_urdf(EI=trial, segments=segments, tip_mass=0.5, shape="clamped-mass"))
        robot = load_robot(path, gravity=False)
        ei = ei_for_frequency(robot, "beam", 3.7)
        sized = robot.with_parameters(EI={"beam": ei})
        assert locked_frequencies(sized, "beam")[0] == pytest.approx(3.7, rel=1e-10)
        # and f^2 / EI is one constant: the ratio of any two EIs is the ratio of the frequencies squared
        f1 = locked_frequencies(robot, "beam")[0]
        assert f1**2 / trial == pytest.approx(3.7**2 / ei, rel=1e-10)


def test_bad_input(write_urdf):
    robot = load_robot(write_urdf(cantilever_urdf()), gravity=False)
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ParameterError, match="beam: target frequency must be a positive number"):
            ei_for_frequency(robot, "beam", bad)
    with pytest.raises(LinkNotFound, match="unknown flexible link 'shoulder'; the robot has: beam"):
        ei_for_frequency(robot, "shoulder", 1.0)
    with pytest.raises(ParameterError, match="beam: no transverse bending family"):
        ei_for_frequency(robot, "beam", 1.0, family="transverse")


def test_flexify_frequency_writes_the_ei_of_the_theory(write_urdf, tmp_path, capsys):
    """``flexify --frequency``: the file's EI is the one that gives the frequency (theory, as above),
    and the robot loaded from it has it (the model)."""
    src = write_urdf(cantilever_urdf(flexible=False), "rigid.urdf")
    out = tmp_path / "flex.urdf"
    argv = f"flexify {src} --link beam --frequency 5 --segments 32 -o {out}"
    assert main(shlex.split(argv)) == 0
    assert "for 5 Hz" in capsys.readouterr().out
    (el,) = ET.parse(out).getroot().findall("flexible")
    assert float(el.get("EI")) == pytest.approx(theory_ei(5.0, CANTILEVER_LAMBDAS[0]), rel=1e-3)
    robot = load_robot(out, gravity=False)
    assert robot.natural_frequencies(robot.neutral())[0] == pytest.approx(5.0, rel=1e-9)


def test_flexify_frequency_needs_one_of_ei_and_frequency(write_urdf, tmp_path, capsys):
    src = write_urdf(cantilever_urdf(flexible=False), "rigid.urdf")
    out = tmp_path / "flex.urdf"
    for options, message in (
        ("--EI 3 --frequency 5", "--link beam: give --EI or --frequency, not both"),
        ("--frequency -1", "beam: target frequency must be a positive number [Hz], got -1.0"),
        ("--modes 2", "--link beam: --EI VALUE is required (bending stiffness [N m^2]), or instead --frequency HZ"),
    ):
        assert main(shlex.split(f"flexify {src} --link beam {options} -o {out}")) == 2
        err = capsys.readouterr().err
        assert err == f"micromacro flexify: error: {message}" + err.split(message, 1)[1] and err.count("\n") == 1
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["rigid.urdf"]  # no temporary left


def test_flexify_frequency_of_both_families_on_a_stock_arm(tmp_path):
    """The xArm7's forearm sized for 7 Hz in one plane and 9 Hz in the other: each family's own
    first locked frequency (the other family held) is its target."""
    out = tmp_path / "x.urdf"
    argv = (
        f"flexify example-robot-data:xarm7 --lock joint3=0 --link link4 --frequency 7 --frequency-transverse 9 "
        f"-o {out} -q"
    )
    assert main(shlex.split(argv)) == 0
    robot = load_robot(out, gravity=False)
    assert locked_frequencies(robot, "link4", "primary")[0] == pytest.approx(7.0, rel=1e-9)
    assert locked_frequencies(robot, "link4", "transverse")[0] == pytest.approx(9.0, rel=1e-9)
