"""Configuration validation: every bad value names its key, value and range; nothing half-applied."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bilateral.config import SimConfig, apply, parse_toml
from bilateral.controllers import SmcParams
from bilateral.params import ConfigError


@pytest.mark.parametrize(
    "key,value,fragment",
    [
        ("alpha", 1.2, "(0.5, 1)"),
        ("alpha", 0.5, "(0.5, 1)"),
        ("nu", 0.0, "(0, 1)"),
        ("nu", 1.0, "(0, 1)"),
        ("rho1", -1.0, "[0, 10000]"),
        ("lambda_", math.nan, "not finite"),
        ("epsilon", math.inf, "not finite"),
        ("lambda_", "8", "not a number"),
        ("lambda_", True, "not a number"),
    ],
)
def test_smc_params_reject(key: str, value: object, fragment: str) -> None:
    with pytest.raises(ConfigError) as err:
        SmcParams(**{key: value})
    assert err.value.key == key
    assert fragment in str(err.value)
    assert repr(value) in str(err.value)


def test_nested_errors_carry_the_dotted_key() -> None:
    with pytest.raises(ConfigError) as err:
        apply(SimConfig(), {"slave": {"gains": {"fntsmc": {"alpha": 2.0}}}})
    assert err.value.key == "slave.gains.fntsmc.alpha"
    assert "2.0" in str(err.value) and "(0.5, 1)" in str(err.value)


def test_unknown_keys_are_rejected_with_the_known_ones() -> None:
    with pytest.raises(ConfigError) as err:
        apply(SimConfig(), {"master": {"gains": {"fntsmc": {"lamda": 8}}}})
    assert err.value.key == "master.gains.fntsmc.lamda"
    assert "unknown key" in str(err.value) and "lambda" in str(err.value)


def test_negative_gain_and_bad_choice() -> None:
    with pytest.raises(ConfigError, match=r"master\.gains\.pid\.kp: -3\.8 is out of range"):
        apply(SimConfig(), {"master": {"gains": {"pid": {"kp": -3.8}}}})
    with pytest.raises(ConfigError, match=r"slave\.observer: 'kalman' is not one of: afob, ndo, rtob"):
        apply(SimConfig(), {"slave": {"observer": "kalman"}})


def test_rejected_change_leaves_the_original_unchanged() -> None:
    base = SimConfig()
    with pytest.raises(ConfigError):
        apply(base, {"master": {"gains": {"fntsmc": {"lambda": 9.0, "alpha": 7.0}}}})
    assert base.master.gains.fntsmc.lambda_ == 8.0


def test_toml_round_trip_and_errors() -> None:
    cfg = parse_toml("""
scenario = "contact-stiff"
duration_s = 5.0
[slave.gains.fntsmc]
lambda = 6.5
rho1 = 12
[master_rig]
coulomb_nm = 0.08
[wall_custom]
ke_nm_rad = 12.0
""")
    assert cfg.scenario == "contact-stiff"
    assert cfg.slave.gains.fntsmc.lambda_ == 6.5 and cfg.slave.gains.fntsmc.rho1 == 12.0
    assert cfg.master.gains.fntsmc.lambda_ == 8.0
    assert cfg.master_rig.coulomb_nm == 0.08 and cfg.master_rig.inertia_factor == 1.1
    assert cfg.resolve_scenario().wall.ke_nm_rad == 12.0  # type: ignore[union-attr]
    with pytest.raises(ConfigError, match="not valid TOML"):
        parse_toml("scenario = ", "bad.toml")
    with pytest.raises(ConfigError, match=r"slave\.gains\.fntsmc\.nu: 1\.5 is out of range"):
        parse_toml("[slave.gains.fntsmc]\nnu = 1.5\n")
    with pytest.raises(ConfigError, match="expected a table"):
        parse_toml("slave = 3\n")


def test_manual_scenario_needs_a_duration() -> None:
    with pytest.raises(ConfigError, match="duration_s"):
        SimConfig(scenario="manual").run_length_s()
    assert SimConfig(scenario="manual", duration_s=2.0).run_length_s() == 2.0


def test_push_timing_cross_check() -> None:
    with pytest.raises(ConfigError, match=r"scenarios\.push_soft\.down_s"):
        apply(SimConfig(), {"scenarios": {"push_soft": {"down_s": 11.0}}})


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_alpha_accepts_exactly_the_open_interval(x: float) -> None:
    ok = 0.5 < x < 1.0
    try:
        SmcParams(alpha=x)
    except ConfigError:
        assert not ok
    else:
        assert ok


def test_csv_columns_convert_angles_only(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Old code: the column model_k_nm_deg held N m/rad x 57.3 (every _rad suffix was renamed)."""
    import numpy as np

    from bilateral.config import SimConfig, apply
    from bilateral.simulator import simulate
    from services.report import write_csv

    r = simulate(apply(SimConfig(), {"scenario": "contact-stiff", "duration_s": 14.0, "coupling": {"kind": "mmt"}}))
    f = tmp_path / "run.csv"
    write_csv(r, f)
    header = f.read_text().splitlines()[0].split(",")
    table = np.loadtxt(f, delimiter=",", skiprows=1)
    assert "slave_model_k_nm_rad" in header and "slave_model_k_nm_deg" not in header
    k = table[:, header.index("slave_model_k_nm_rad")]
    assert np.allclose(k, r.slave["model_k_nm_rad"], rtol=1e-6) and np.abs(k).max() > 1.0  # a wall was fitted
    assert np.allclose(table[:, header.index("slave_theta_deg")], np.degrees(r.slave["theta_rad"]), atol=1e-5)
