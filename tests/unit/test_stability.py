"""Tests for the stability analysis (SPEC section 4): analysis.stability, analysis.margins,
analysis.excitation and the stability run's config validation.

Reference margins come from python-control on the *true* systems, never from the code under test.
Data are made exact for the estimator's zero-order-hold assumption: each system is sampled with
``control.sample_system(..., "zoh")`` (through state space: a transfer function with poles at
0.9999 loses digits) and driven by held inputs with ``control.forced_response``. The loop is the
DDPG agent's situation: ``e`` held for 1 s drives ``C``; its output ``u``, sampled every second and
held, drives ``P``.
"""

from __future__ import annotations

import json
import math

import control
import numpy as np
import pytest

from valve_torchrl.analysis.excitation import prbs_reference
from valve_torchrl.analysis.margins import analyse_loop, loop_margins, snap_integrators
from valve_torchrl.analysis.stability import PAPER, estimate_loop
from valve_torchrl.analysis.tfest import estimate_tf
from valve_torchrl.config import ConfigError, PIDConfig, StabilityConfig
from valve_torchrl.controllers import make_controller
from valve_torchrl.stability_run import validate_stability

pytestmark = pytest.mark.filterwarnings("error")

DT = 1.0
C_PAPER = control.tf(*PAPER["C"].values())
P_PAPER = control.tf(*PAPER["P"].values())


def held_levels(n, seed, low=-1.0, high=1.0, dwell=(10, 60), rest=20):
    """Random levels held for ``dwell`` samples; 0 for the first ``rest`` samples (at rest)."""
    rng = np.random.default_rng(seed)
    out = np.zeros(n)
    i = rest
    while i < n:
        k = int(rng.integers(dwell[0], dwell[1] + 1))
        out[i : i + k] = rng.uniform(low, high)
        i += k
    return out


def zoh_response(sys, t, u):
    """Exact samples of ``sys`` driven by ``u`` held over each sample interval, from rest."""
    d = control.sample_system(control.ss(sys), DT, method="zoh")
    return np.asarray(control.forced_response(d, T=t, U=u).outputs).reshape(-1)


def margins_of(sys):
    gm, pm, _, wpc, wgc, _ = control.stability_margins(sys)
    return 20 * math.log10(gm), pm, wpc, wgc


def test_paper_printed_models_give_the_paper_margins():
    # The paper's printed C(s) and P(s) reproduce its GM 10.9 dB and PM 68.0 deg to the printed
    # digit (10.85 dB and 68.05 deg: the paper's figures are rounded, or truncated, to 0.1).
    m = loop_margins(C_PAPER * P_PAPER)
    assert m["gm_db"] == pytest.approx(PAPER["gm_db"], abs=0.06)
    assert m["pm_deg"] == pytest.approx(PAPER["pm_deg"], abs=0.06)
    assert not m["gm_infinite"] and not m["pm_infinite"]


def test_estimated_loop_margins_match_the_true_loop():
    n = 4000
    t = np.arange(n) * DT
    e = held_levels(n, seed=1, low=-10.0, high=10.0, dwell=(20, 150))
    u = zoh_response(C_PAPER, t, e)
    y = zoh_response(P_PAPER, t, u)
    y = y + 0.05 * np.random.default_rng(0).standard_normal(n)  # flow-meter noise, 0.05 rms
    fits = estimate_loop(t, e, u, y)  # np = 3, nz = 2: the true structures
    assert fits.C.fit_percent > 99.0 and fits.P.fit_percent > 95.0
    got = analyse_loop(fits.C.sys, fits.P.sys)
    gm_db, pm, wpc, wgc = margins_of(C_PAPER * P_PAPER)
    assert got["gm_db"] == pytest.approx(gm_db, abs=0.1)
    assert got["pm_deg"] == pytest.approx(pm, abs=0.5)
    assert got["phase_crossover_rad_s"] == pytest.approx(wpc, rel=0.01)
    assert got["gain_crossover_rad_s"] == pytest.approx(wgc, rel=0.01)
    true_cl = control.feedback(C_PAPER * P_PAPER, 1).poles()
    assert got["closed_loop"]["stable"] is bool(np.all(true_cl.real < 0)) is True
    assert got["closed_loop"]["max_real_part"] == pytest.approx(np.max(true_cl.real), rel=0.02)
    json.dumps(got)  # JSON-ready


def test_analytic_pid_margins_match_python_control_on_the_true_plant():
    # P_true: the FOPTD lag with two extra 20 s lags, so the PID loop has both crossovers.
    p_true = control.tf([3.8163], [156.46, 1.0]) * control.tf([1.0], [20.0, 1.0]) ** 2
    pid = make_controller(PIDConfig(dt=0.1), 0.1)
    c_an = pid.transfer_function()
    gm_db, pm, wpc, wgc = margins_of(c_an * p_true)  # independently of the estimate
    n = 3000
    t = np.arange(n) * DT
    u = held_levels(n, seed=2, low=-10.0, high=10.0, dwell=(20, 120))
    y = zoh_response(p_true, t, u)
    p_est = estimate_tf(t, u, y, 3, 0)
    got = analyse_loop(c_an, p_est.sys)
    assert got["gm_db"] == pytest.approx(gm_db, abs=0.1)
    assert got["pm_deg"] == pytest.approx(pm, abs=0.5)
    assert got["phase_crossover_rad_s"] == pytest.approx(wpc, rel=0.01)
    assert got["gain_crossover_rad_s"] == pytest.approx(wgc, rel=0.01)


def test_iodelay_enters_the_loop_as_pade():
    p = control.tf([0.02], [1.0, 0.01])
    c = control.tf([0.5, 0.01], [1.0, 0.0])
    got = analyse_loop(c, p, p_delay=5.0, pade_order=6)
    ref = control.stability_margins(c * p * control.tf(*control.pade(5.0, 6)))
    assert got["pm_deg"] == pytest.approx(ref[1], rel=1e-9)
    assert got["gm_db"] == pytest.approx(20 * math.log10(ref[0]), rel=1e-9)


def test_infinite_margins_are_null_with_a_flag():
    m = loop_margins(control.tf([1.0], [1.0, 1.0, 0.0]))  # 1/(s(s+1)): phase never reaches -180
    assert m["gm_infinite"] is True and m["gm"] is None and m["gm_db"] is None
    assert m["phase_crossover_rad_s"] is None
    assert m["pm_deg"] == pytest.approx(control.stability_margins(control.tf([1.0], [1.0, 1.0, 0.0]))[1])
    m = loop_margins(control.tf([0.1], [1.0, 1.0]))  # |L| < 1 everywhere: no gain crossover
    assert m["pm_infinite"] is True and m["pm_deg"] is None and m["gain_crossover_rad_s"] is None
    json.dumps(m)


def test_snap_integrators_only_touches_slow_real_roots():
    den = np.poly([1.4e-5, -0.02, -13.0])
    snapped, which = snap_integrators(den, 5e-5)
    assert snapped[-1] == 0.0
    assert np.sort(np.roots(snapped).real) == pytest.approx([-13.0, -0.02, 0.0], abs=1e-9)
    assert which == pytest.approx([1.4e-5])
    same, none = snap_integrators(den, 1e-6)
    assert np.array_equal(same, den) and none.size == 0
    cplx = np.poly([-1e-6 + 1e-6j, -1e-6 - 1e-6j, -1.0])  # a slow complex pair is left alone
    assert np.array_equal(snap_integrators(cplx, 1e-3)[0], cplx)


# ------------------------------------------------------------------------------ PRBS
PRBS = {"low": 30.0, "high": 90.0, "min_dwell": 50.0, "max_dwell": 250.0, "duration": 2000.0}


def test_prbs_is_seeded_and_reproducible():
    a = prbs_reference(**PRBS, seed=3)
    b = prbs_reference(**PRBS, seed=3)
    c = prbs_reference(**PRBS, seed=4)
    assert a == b
    assert a.times != c.times or a.values != c.values
    assert a.kind == "steps"


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("quantum", [1.0, 0.5])
def test_prbs_bounds_and_dwell(seed, quantum):
    w = prbs_reference(**PRBS, seed=seed, quantum=quantum, start=50.0)
    times, values = np.array(w.times), np.array(w.values)
    assert times[0] == 0.0 and values[0] == 50.0
    assert np.all((values >= PRBS["low"]) & (values <= PRBS["high"]))
    dwell = np.diff(np.append(times, PRBS["duration"]))
    assert np.all(dwell[:-1] >= PRBS["min_dwell"] - 1e-9)
    assert np.all(dwell[:-1] <= PRBS["max_dwell"] + 1e-9)
    assert dwell[-1] >= PRBS["min_dwell"] - 1e-9  # the last level, held to the end, too
    assert np.allclose(times / quantum, np.round(times / quantum))  # switches on sample instants
    assert len(times) >= PRBS["duration"] / PRBS["max_dwell"] - 1


def test_prbs_rejects_an_empty_dwell_range():
    with pytest.raises(ValueError, match="min_dwell"):
        prbs_reference(30.0, 90.0, 10.2, 10.8, 100.0, 0, quantum=1.0)


# ------------------------------------------------------------------------ bad config
def _cfg(**changes) -> StabilityConfig:
    cfg = StabilityConfig(controller=PIDConfig())
    for dotted, value in changes.items():
        obj, *path, leaf = [cfg, *dotted.split("__")]
        for p in path:
            obj = getattr(obj, p)
        setattr(obj, leaf, value)
    return cfg


def test_default_typed_config_is_valid_and_the_papers():
    cfg = _cfg()
    validate_stability(cfg)  # raises on an invalid default
    for part in (cfg.estimation.controller, cfg.estimation.plant):  # SPEC section 4: np = 3, nz = 2
        assert (part.n_poles, part.n_zeros) == (3, 2)
    assert cfg.excitation == "reference" and cfg.reference.name == "benchmark"


@pytest.mark.parametrize(
    ("changes", "key"),
    [
        ({"estimation__plant__n_zeros": 4}, "estimation.plant.n_zeros"),
        ({"estimation__controller__n_zeros": 3, "estimation__controller__n_poles": 2},
         "estimation.controller.n_zeros"),
        ({"estimation__plant__n_poles": 0}, "estimation.plant.n_poles"),
        ({"estimation__sample_dt": 0.25}, "estimation.sample_dt"),
        ({"estimation__sample_dt": -1.0}, "estimation.sample_dt"),
        ({"estimation__plant__iodelay": -1.0}, "estimation.plant.iodelay"),
        ({"estimation__method": "arx"}, "estimation.method"),
        ({"estimation__initial_state": "backcast"}, "estimation.initial_state"),
        ({"excitation": "chirp"}, "excitation"),
        ({"excitation": "prbs", "prbs__high": 10.0}, "prbs.high"),
        ({"excitation": "prbs", "prbs__min_dwell": 0.0}, "prbs.min_dwell"),
        ({"excitation": "prbs", "prbs__max_dwell": 20.0}, "prbs.max_dwell"),
        ({"analysis__pade_order": 0}, "analysis.pade_order"),
        ({"sim__duration": 30.0}, "sim.duration"),
        ({"plant__T": 0.0}, "plant.T"),
    ],
)
def test_bad_config_names_the_key(changes, key):
    cfg = _cfg(**changes)
    cfg.sim.dt = 0.1
    with pytest.raises(ConfigError) as err:
        validate_stability(cfg)
    assert key in str(err.value)


def test_a_slow_closed_loop_gets_a_step_horizon_that_covers_its_slowest_mode():
    """A fitted loop (3 poles and 2 zeros each, the PID's run with the plant's delay estimated) whose
    slowest closed-loop pole has a time constant of 7480 s: python-control's own horizon was 17 s
    (sized from the Pade delay's fast poles), so the response ended near 0.06 and step_info failed."""
    from valve_torchrl.analysis.margins import closed_loop_step

    C = control.tf([4.7940105246563265, 0.1657612419834887, 0.0012795680436592865],
                   [1.0, 14.30452771885702, 0.2892601956381968, 2.4428121198945035e-05])
    P = control.tf([0.01255951806892827, 1.9863287054173003e-06, 4.344878594647704e-07],
                   [1.0, 0.0008573516350404788, 3.2898698153026184e-05, 5.4526727151871834e-08])
    T = control.feedback(C * P * control.tf(*control.pade(2.5, 6)), 1)
    tau = -1.0 / float(np.max(np.asarray(T.poles()).real))
    assert 7000 < tau < 8000 and control.step_response(T).time[-1] < 100  # python-control's horizon
    t, y = closed_loop_step(T)
    assert t[-1] >= 5 * tau and abs(y[-1] - control.dcgain(T)) < 0.01 * abs(control.dcgain(T))
    info = analyse_loop(C, P, p_delay=2.5, pade_order=6)["closed_loop"]["step_info"]
    assert 0 < info["SettlingTime"] < t[-1]
    # a loop that python-control's horizon already covers keeps it exactly
    fast = control.feedback(control.tf([2.0], [10.0, 1.0]), 1)
    ref = control.step_response(fast)
    t2, y2 = closed_loop_step(fast)
    assert np.array_equal(t2, ref.time) and np.array_equal(y2, np.asarray(ref.outputs).reshape(-1))


@pytest.mark.parametrize("kind", ["foptd", "perturbation", "foptd_perturbed"])
def test_process_tf_is_the_plant_with_no_spurious_zeros(kind):
    """1/((s+1)(5s+1)(10s+1)) (times k/(Ts+1) for foptd_perturbed) has no finite zero; ss2tf's
    round-off left leading coefficients of ~1e-16 that gave zeros at +-4.75e6 rad/s (one in the
    right half plane) in stability.json."""
    from valve_torchrl.analysis.stability import process_tf
    from valve_torchrl.config import PlantConfig
    from valve_torchrl.plant.process import PERTURBATION_DEN

    plant = PlantConfig(kind=kind)
    G, delay = process_tf(plant)
    den = {"foptd": [plant.T, 1.0], "perturbation": PERTURBATION_DEN,
           "foptd_perturbed": np.polymul([plant.T, 1.0], PERTURBATION_DEN)}[kind]
    gain = 1.0 if kind == "perturbation" else plant.k
    assert G.zeros().size == 0
    expected = control.tf([gain], list(den))
    w = np.logspace(-3, 1, 9)
    np.testing.assert_allclose(G(1j * w), expected(1j * w), rtol=1e-9)
    assert delay == (0.0 if kind == "perturbation" else plant.L)
