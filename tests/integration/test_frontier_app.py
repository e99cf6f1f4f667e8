"""The frontier app: outputs, fronts, members equal to single runs, named overlays, bad input."""

import csv
import json
import math

import numpy as np
import pytest

from valve_torchrl.analysis.frontier import non_dominated
from valve_torchrl.config import ConfigError
from valve_torchrl.evaluation import run_evaluation
from valve_torchrl.frontier_evaluation import RESULT_FILES, run_frontier
from valve_torchrl.io import RunDirError

SHORT = ["experiment=expt2_benchmark", "sim.duration=300", "frontier.named=[pid]", "frontier.simc_tau_c=[20.0,80.0]"]
GRID = ["frontier.grid.Kp=[0.3,1.5,6.0]", "frontier.grid.Ki=[0.002,0.02]"]






def test_grid_run_writes_fronts_and_matches_single_runs(app_cfg, tmp_path, scripted_policy):
    pols = [scripted_policy(tmp_path / f"p{i}.pt", g) for i, g in enumerate((0.5, 3.0))]
    cfg = app_cfg("frontier", [*SHORT, *GRID, f"policies=[{pols[0]},{pols[1]}]"])
    out = tmp_path / "run"
    result = run_frontier(cfg, out)
    assert all((out / name).is_file() for name in RESULT_FILES)
    doc = json.loads((out / "frontier.json").read_text())
    assert doc["n_members"] == 6 and len(doc["points"]) == 6
    assert [(p["Kp"], p["Ki"]) for p in doc["points"]][:2] == [(0.3, 0.002), (0.3, 0.02)]  # product order
    iae = np.array([p["iae"] for p in doc["points"]])
    travel = np.array([p["valve_travel"] for p in doc["points"]])
    rev = np.array([p["valve_reversals"] for p in doc["points"]])
    assert doc["front_travel"] == non_dominated(iae, travel).tolist()
    assert doc["front_reversals"] == non_dominated(iae, rev).tolist()
    assert np.all(np.diff(travel[doc["front_travel"]]) > 0)
    rows = list(csv.DictReader((out / "frontier.csv").open()))
    assert len(rows) == 6 and float(rows[3]["iae"]) == pytest.approx(iae[3], rel=1e-9)
    assert {"pid", "simc", "policy_0", "policy_1"} == set(doc["named"])
    assert [m["tau_c"] for m in doc["named"]["simc"]] == [20.0, 80.0]
    assert doc["named"]["policy_1"]["path"] == str(pols[1])
    assert doc["named"]["policy_0"]["iae"] != doc["named"]["policy_1"]["iae"]
    assert (out / "frontier.png").stat().st_size > 20_000
    assert result["front_travel"] == doc["front_travel"]

    # Every member, and every named controller, is the evaluation app's single run (same noise).
    for j, (kp, ki) in enumerate([(0.3, 0.002), (6.0, 0.02)]):
        member = doc["points"][0 if j == 0 else 5]
        ev = app_cfg("evaluate", ["experiment=expt2_benchmark", "sim.duration=300", "figures=false",
                                      "controller=pid", f"controller.Kp={kp}", f"controller.Ki={ki}", "controller.Kd=0"])
        single = run_evaluation(ev, tmp_path / f"ev{j}")["pid"]
        for key in ("iae", "ise", "valve_travel", "valve_reversals", "control_tv"):
            assert member[key] == pytest.approx(single[key], rel=1e-9), key
    ev = app_cfg("evaluate", ["experiment=expt2_benchmark", "sim.duration=300", "figures=false",
                                  "controller=pi_simc", "controller.tau_c=80"])
    single = run_evaluation(ev, tmp_path / "ev_simc")["pi_simc"]
    assert doc["named"]["simc"][1]["iae"] == pytest.approx(single["iae"], rel=1e-9)
    ev = app_cfg("evaluate", ["experiment=expt2_benchmark", "sim.duration=300", "figures=false"])
    assert doc["named"]["pid"]["iae"] == pytest.approx(run_evaluation(ev, tmp_path / "ev_pid")["pid"]["iae"], rel=1e-12)
    assert set(doc["named"]["pid"]["distance"]) == {"front_iae", "iae_ratio", "front_travel", "travel_ratio"}


def test_sobol_samples_within_bounds_and_simc_family(app_cfg, tmp_path):
    cfg = app_cfg("frontier", [*SHORT, "frontier.samples=8", "frontier.bounds.Kp=[0.1,10]",
                                   "frontier.bounds.Ki=[0.001,0.1]", "figures=false", "frontier.named=[]"])
    doc = run_frontier(cfg, tmp_path / "a")
    kp = np.array([p["Kp"] for p in doc["points"]])
    ki = np.array([p["Ki"] for p in doc["points"]])
    assert len(kp) == 8 and kp.min() >= 0.1 and kp.max() <= 10 and ki.min() >= 0.001 and ki.max() <= 0.1
    # Log-space sampling: the geometric midpoint splits the members roughly in half.
    assert 2 <= int((kp < 1.0).sum()) <= 6
    again = run_frontier(cfg, tmp_path / "b")
    assert [p["Kp"] for p in again["points"]] == kp.tolist()  # seeded
    simc = run_frontier(app_cfg("frontier", [*SHORT, "frontier.family=simc", "frontier.grid.tau_c=[5,20,80]",
                                                 "figures=false"]), tmp_path / "c")
    assert [p["tau_c"] for p in simc["points"]] == [5.0, 20.0, 80.0]
    assert simc["points"][1]["Kp"] == pytest.approx(1.822, abs=5e-4)  # the SIMC PI
    assert simc["points"][1]["iae"] == pytest.approx(simc["named"]["simc"][0]["iae"], rel=1e-9)
    pid = run_frontier(app_cfg("frontier", [*SHORT, "frontier.family=pid", "frontier.grid.Kp=[0.3631]",
                                                "frontier.grid.Ki=[0.0045]", "frontier.grid.Kd=[-1.72,0.0]",
                                                "figures=false"]), tmp_path / "d")
    assert pid["points"][0]["iae"] == pytest.approx(pid["named"]["pid"]["iae"], rel=1e-9)  # the paper's PID


def test_default_grid_composes_to_1024_members(app_cfg):
    from valve_torchrl.frontier_evaluation import members

    cfg = app_cfg("frontier", ["experiment=expt5_arbitrary"]).cfg
    params = members(cfg.frontier, 0)
    assert len(params["Kp"]) == 1024 and params["Kp"].min() == 0.02 and params["Kp"].max() == 100.0


@pytest.mark.parametrize(("overrides", "match"), [
    (["frontier.family=simc", "frontier.grid.tau_c=[10.0,0.0]"], r"frontier.grid.tau_c must be > 0 s"),
    (["frontier.family=simc", "frontier.grid.tau_c=[-5.0]"], r"frontier.grid.tau_c must be > 0 s"),
    (["frontier.simc_tau_c=[20.0,-1.0]"], r"frontier.simc_tau_c must be > 0 s"),
    (["frontier.grid.Kp=[]"], r"frontier.grid.Kp must be a non-empty list"),
    (["frontier.grid.Ki=[0.01,nan]"], r"frontier.grid.Ki must be a finite number > 0 .*, got nan at index 1"),
    (["frontier.grid.Kp=[1.0,-0.5]"], r"frontier.grid.Kp must be >= 0"),
    (["frontier.grid.Ki=[0.0,0.01]"], r"frontier.grid.Ki must be > 0"),
    (["frontier.family=pd"], r"frontier.family must be one of \['pi', 'pid', 'simc'\]"),
    (["frontier.samples=0"], r"frontier.samples must be >= 1"),
    (["frontier.samples=4", "frontier.bounds.Ki=[0.1,0.01]"], r"frontier.bounds.Ki must be \[low, high\]"),
    (["frontier.samples=4", "frontier.bounds.Kp=[0.0,10.0]"], r"frontier.bounds.Kp must be > 0 \(sampled in log space\)"),
    (["frontier.named=[pid,magic]"], r"frontier.named\[1\]: unknown controller 'magic'; options are \["),
    (["frontier.named=[pid,ddpg]"], r"frontier.named\[1\] must be a controller option other than ddpg"),
    (["policies=[/nonexistent/policy.pt]"], r"policies\[0\] must be an existing policy.pt file"),
    (["experiment=expt1_doe"], r"cases must be empty"),
    (["plant.L=-1"], r"plant.L must be >= 0 s"),
])
def test_bad_input_names_the_key_and_writes_nothing(overrides, match, app_cfg, tmp_path):
    out = tmp_path / "run"
    with pytest.raises(ConfigError, match=match):
        run_frontier(app_cfg("frontier", [*SHORT, *GRID, *overrides]), out)
    assert not out.exists()


def test_a_corrupt_policy_is_refused_before_the_members_run(app_cfg, tmp_path, monkeypatch):
    """The policy files are loaded first: a bad one used to be found after the whole batch ran."""
    from valve_torchrl import frontier_evaluation
    from valve_torchrl.controllers.policy import PolicyError

    bad = tmp_path / "policy.pt"
    bad.write_bytes(b"not a TorchScript archive")

    def batch(*args, **kwargs):
        raise AssertionError("the members ran before the policy file was checked")

    monkeypatch.setattr(frontier_evaluation, "evaluate_gains", batch)
    out = tmp_path / "run"
    with pytest.raises(PolicyError, match=str(bad)):
        run_frontier(app_cfg("frontier", [*SHORT, *GRID, f"policies=[{bad}]"]), out)
    assert not out.exists()


def test_existing_results_are_never_overwritten(app_cfg, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "frontier.json").write_text("{}\n")
    with pytest.raises(RunDirError):
        run_frontier(app_cfg("frontier", [*SHORT, *GRID]), out)
    assert (out / "frontier.json").read_text() == "{}\n" and not (out / "frontier.csv").exists()


def test_interpolate_is_importable_from_the_app():
    from valve_torchrl import frontier

    f = frontier.front_of([30.0, 10.0], [5.0, 500.0])
    assert frontier.interpolate(f, 50.0) == pytest.approx(20.0) and math.isnan(frontier.interpolate(f, 1.0))
