"""The command line of benchmarks.riccati (its solves are those of tests/test_radi.py)."""

import pytest

from benchmarks import riccati


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--model", "external"], "invalid choice: 'external'"),
        (["--model", "fenics", "--u-max", "2"], "the FEniCS model's inflow peak is fixed at 1"),
        (["--model", "cylinder", "--re", "0"], "--re 0.0 / --u-max 1.0: Reynolds number"),
        (["--model", "cylinder", "--u-max", "-1"], "positive finite velocity, got -1.0"),
    ],
)
def test_bad_flow_or_model_is_refused_before_any_solve(argv, message, tmp_path, capsys):
    with pytest.raises(SystemExit):
        riccati.main([*argv, "--out", str(tmp_path / "r.json")])
    assert message in capsys.readouterr().err
