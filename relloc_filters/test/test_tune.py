"""The ``tune`` CLI: ssIEKF fit from a spec, RINCF gains through the attitude package."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from relloc_filters.tune_cli import main

SPEC = {
    "ssiekf": {
        "dt": 0.05,
        "process_noise_std": 0.3,
        "measurement_noise_std": 0.1,
        "grid": {"v_max": 5.0, "w_max": 5.0, "n_v": 3, "n_w": 3},
    }
}


def test_ssiekf_writes_node_parameters_and_reports_progress(tmp_path, capsys):
    spec = tmp_path / "spec.yaml"
    spec.write_text(yaml.safe_dump(SPEC))
    out, js = tmp_path / "params.yaml", tmp_path / "fit.json"
    assert main(["ssiekf", str(spec), "-o", str(out), "--json", str(js)]) == 0
    cap = capsys.readouterr()
    assert "DARE gains [####################] 100%" in cap.err
    assert "a0" in cap.out and "thesis" in cap.out
    params = yaml.safe_load(out.read_text())["/**"]["ros__parameters"]
    assert len(params["ssiekf_parameters"]) == 5 and params["ssiekf_dt"] == 0.05
    res = json.loads(js.read_text())
    # The node parameters are the fitted coefficients, and a0 is near Table 4.1's 0.135
    # (thesis figure, independent of the code; measured 0.139, margin 20 %).
    assert params["ssiekf_parameters"] == pytest.approx(res["a_alpha"], rel=1e-12)
    assert res["a_alpha"][0] == pytest.approx(0.135, rel=0.2)
    assert np.isfinite(res["r2_alpha"])


def test_bad_spec_is_an_error_not_a_crash(tmp_path, capsys):
    spec = tmp_path / "bad.yaml"
    spec.write_text(yaml.safe_dump({"ssiekf": {"dt": -1.0}}))
    assert main(["ssiekf", str(spec), "--quiet"]) == 2
    spec.write_text(yaml.safe_dump({"ssiekf": {"bogus": 1}}))
    assert main(["ssiekf", str(spec), "--quiet"]) == 2
    assert "unknown ssiekf keys" in capsys.readouterr().err


def test_rincf_gain_matrix_via_the_attitude_package(tmp_path, capsys):
    spec = tmp_path / "rincf.yaml"
    spec.write_text(yaml.safe_dump({"rincf": {"sample_rate": 100.0, "mag_dip_deg": 60.0}}))
    out = tmp_path / "rincf_out.yaml"
    assert main(["rincf", str(spec), "-o", str(out)]) == 0
    res = yaml.safe_load(out.read_text())
    K = np.array(res["K"])
    assert K.shape == (6, 6) and np.all(np.isfinite(K)) and np.any(K != 0.0)
    assert "RINCF gain K" in capsys.readouterr().out
