"""``pss study run --apss-set KEY=VALUE``: a study of the APSS with some of its settings
changed (dotted keys as in the board's YAML, values read as YAML), checked like the board's
configuration and recorded in the JSON."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from firmware_py.cli import main
from firmware_py.config import ControllerConfig
from firmware_py.errors import ConfigError
from sim_hil.studies.runner import apss_config
from sim_hil.studies.study_cli import apss_overrides, study_apss_config


def test_overrides_nest_and_read_yaml_values() -> None:
    got = apss_overrides(["identifier.order=6", "supervisor.enabled=false", "u_max=0.05"])
    assert got == {"identifier": {"order": 6}, "supervisor": {"enabled": False}, "u_max": 0.05}
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        apss_overrides(["order"])
    with pytest.raises(ConfigError, match="a value and as a section"):
        apss_overrides(["supervisor=1", "supervisor.enabled=true"])


def test_the_rest_is_the_studies_configuration() -> None:
    assert study_apss_config("speed", []) is None  # each runner takes its own
    cfg = study_apss_config("dp", ["identifier.order=4", "supervisor.bias_periods=100"])
    assert isinstance(cfg, ControllerConfig)
    base = apss_config("dp")
    assert cfg.identifier.order == 4 and cfg.supervisor.bias_periods == 100
    assert cfg.washout_s == base.washout_s and cfg.pole_shift == base.pole_shift
    assert cfg.supervisor.enabled  # the studies' supervisor, with one setting changed
    with pytest.raises(ConfigError) as err:
        study_apss_config("speed", ["identifier.order=9"])
    assert err.value.field == "identifier.order"


def test_the_run_uses_and_records_them(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = {}
    for name, extra in (
        ("default", []),
        ("changed", ["--apss-set", "u_max=0.05", "--apss-set", "u_min=-0.05"]),
    ):
        path = tmp_path / f"{name}.json"
        rc = main(["study", "run", "smib-weak-tie", "--pss", "apss", "--workers", "0",
                   "--commission", "5", "--json", str(path), *extra])  # fmt: skip
        assert rc == 0
        out[name] = json.loads(path.read_text())
    assert "apss_set" not in out["default"] and out["changed"]["apss_set"] == [
        "u_max=0.05",
        "u_min=-0.05",
    ]
    (d,), (c,) = out["default"]["runs"], out["changed"]["runs"]
    assert d["metrics"]["max_abs_u"] > 0.05 >= c["metrics"]["max_abs_u"] - 1e-12
    assert main(["study", "run", "smib-weak-tie", "--apss-set", "u_mx=1"]) != 0
    assert "u_mx: unknown setting" in capsys.readouterr().err
