"""``forceopt fit --solver``: least_squares only; IPOPT is refused with one line (it stays a Python option)."""

from __future__ import annotations

import pytest

from forceopt.cli.fit import fit_config
from forceopt.cli.main import main
from forceopt.fit import FitConfig


@pytest.mark.parametrize("value", ["casadi", "CASADI"])
def test_solver_casadi_is_one_line_naming_the_flag_and_the_alternative(value, capsys):
    # checked before any work: no data is read, so a made-up id is enough
    code = main(["fit", "--sequence", "nothing", "--solver", value])
    err = capsys.readouterr().err.strip().splitlines()
    err = [line for line in err if not line.startswith("pybullet build time")]  # PyBullet's import banner
    assert code == 2
    assert len(err) == 1 and "Traceback" not in err[0]
    assert f"--solver {value}" in err[0] and "--solver scipy" in err[0]


def test_an_unknown_solver_names_the_only_choice(capsys):
    assert main(["fit", "--sequence", "nothing", "--solver", "ipopt"]) == 2
    assert "the only choice is scipy" in capsys.readouterr().err


def test_the_cli_default_is_scipy_and_the_python_api_keeps_ipopt():
    assert fit_config({}).solver == "scipy" == fit_config({("solver",): "scipy"}).solver
    assert FitConfig(solver="casadi", prior="minnorm", w_magnitude=1e-5).solver == "casadi"
