"""The ARMA studies and their command line (pss study linear-example / arma)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from firmware_py.cli import main
from sim_hil.studies.arma import Reference, run_linear_example

KEYS = {
    "rms_tracking_error",
    "max_abs_output",
    "closed_loop_stable",
    "open_loop_poles",
    "alpha_mean",
    "steps",
}


@pytest.mark.parametrize("seed", range(5))
def test_linear_example_acceptance(seed: int) -> None:
    """Closed loop stable and RMS tracking error ≤ 0.15 after step 100 (measured 0.120-0.123
    over seeds 0-4 with the ARMA configuration's α slew of 0.05; 0.066 without the slew)."""
    m = run_linear_example(seed=seed).metrics
    assert m["closed_loop_stable"]
    assert m["rms_tracking_error"] <= 0.15
    assert m["max_abs_output"] <= 20.0


def test_linear_example_cli_json_and_plots(tmp_path: Path) -> None:
    out = tmp_path / "deep" / "le.json"
    assert main(["study", "linear-example", "--json", str(out), "--plot", str(tmp_path)]) == 0
    data = json.loads(out.read_text())
    assert set(data) == KEYS
    poles = sorted(complex(*p).real for p in data["open_loop_poles"])
    assert poles == pytest.approx([-0.85, 0.9, 0.9], abs=1e-9)
    assert (tmp_path / "linear-example-response.png").stat().st_size > 10_000
    assert (tmp_path / "linear-example-poles-alpha.png").stat().st_size > 10_000


def test_arma_cli_zero_reference(tmp_path: Path) -> None:
    out = tmp_path / "a.json"
    rc = main(["study", "arma", "--a", "-1.5,0.7,-0.1", "--b", "0.2,0.1,0.05",
               "--reference", "zero", "--steps", "400", "--json", str(out)])
    assert rc == 0
    data = json.loads(out.read_text())
    assert data["steps"] == 400 and data["closed_loop_stable"] is True


@pytest.mark.parametrize("args, message", [
    (["--reference", "triangle"], "reference"),
    (["--reference", "square:0"], "half period"),
    (["--steps", "50"], "steps"),
    (["--noise", "-1"], "noise"),
])
def test_arma_cli_bad_input(args: list[str], message: str,
                            capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["study", "arma", "--a", "-1.5,0.7,-0.1", "--b", "0.2,0.1,0.05", *args])
    assert rc == 2
    assert message in capsys.readouterr().err


def test_bad_triple_is_an_argparse_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["study", "arma", "--a", "1,2", "--b", "0.2,0.1,0.05"])
    assert exc.value.code == 2
    assert "three comma-separated" in capsys.readouterr().err


def test_reference_parse() -> None:
    r = Reference.parse("square:10")
    assert [r.at(t) for t in (0, 9, 10, 19, 20)] == [1.0, 1.0, -1.0, -1.0, 1.0]
    assert Reference.parse("zero").at(5) == 0.0
