"""Tuning rules against the worked examples of their own sources, and as controller options.

References:
- Skogestad, S. (2003). Simple analytic rules for model reduction and PID controller tuning.
  J. Process Control 13, 291-309. Example E1 (section 3): the half rule turns
  ``g0(s) = (-0.3s+1)(0.08s+1) / ((2s+1)(s+1)(0.4s+1)(0.2s+1)(0.05s+1)^3)`` into the FOPTD model
  ``k = 1, tau1 = 2.5, theta = 1.47``, and SIMC with ``tau_c = theta`` gives the PI settings
  ``Kc = 0.85, tauI = 2.5`` (a reproduction of the example, found with the search tool, prints
  "PI: 0.85", "PI: 2.50" beside the same numbers). In E1 the paper first cancels the LHP zero
  against the nearest lag, ``(0.08s+1)/(0.2s+1) ~ 1/(0.12s+1)`` (its rule for such a pair), which
  ``half_rule`` (lags and inverse-response zeros only) is given as the lag 0.12.
- Issue 13 of this project: on the paper's plant (k = 3.8163, T = 156.46, L = 2.5), the SIMC PI
  with tau_c = 20 s is ``Kp = 1.822, Ki = 0.020244`` (Ti = 4 (tau_c + L) = 90 s, the rule's
  second branch); its Expt-2 IAE is about 16,500 with a valve travel of about 480 %.
- Astrom, K.J. & Hagglund, T. (2006). Advanced PID Control, ISA, eq. (7.5); the AMIGO PI rule was
  designed for a maximum sensitivity Ms = 1.4 (Astrom & Hagglund 2004, "Revisiting the
  Ziegler-Nichols step response method for PID control", J. Process Control 14, 635-650). The
  check below computes Ms of the AMIGO loop with python-control's frequency response and the exact
  delay, an independent measure of the design target.
- Ziegler, J.G. & Nichols, N.B. (1942). Optimum settings for automatic controllers. Trans. ASME
  64, 759-768: the reaction-curve PI is ``K = 0.9 / (R L)`` with reset rate ``0.3 / L``, where
  ``R = k / T`` is the reaction rate of a unit step; the table below is computed by hand from it.
"""

import math

import control
import numpy as np
import pytest

from valve_torchrl.config import ConfigError, TunedPIConfig
from valve_torchrl.controllers import make_controller
from valve_torchrl.controllers.tuning import (
    amigo_pi,
    half_rule,
    lambda_pi,
    plant_foptd,
    simc_pi,
    tuned_gains,
    ziegler_nichols_pi,
)
from valve_torchrl.evaluation import run_evaluation

K, T, L = 3.8163, 156.46, 2.5


def test_skogestad_e1_half_rule():
    # E1 with the LHP zero (0.08s+1) cancelled against (0.2s+1) as the paper does: a lag of 0.12.
    model = half_rule(1.0, lags=(2.0, 1.0, 0.4, 0.12, 0.05, 0.05, 0.05), inverse_zeros=(0.3,))
    assert model.k == 1.0
    assert model.T == pytest.approx(2.5, abs=1e-12)
    assert model.L == pytest.approx(1.47, abs=1e-12)


def test_skogestad_e1_simc_pi_settings():
    Kp, Ki, Kd = simc_pi(1.0, 2.5, 1.47, tau_c=1.47)
    assert Kp == pytest.approx(0.85, abs=0.005)  # the paper's 0.85 (two decimals)
    assert Kp / Ki == pytest.approx(2.5, abs=1e-12)  # tauI = min(tau1, 4 (tau_c + theta)) = tau1
    assert Kd == 0.0


def test_issue_13_simc_example_second_branch():
    Kp, Ki, _ = simc_pi(K, T, L, tau_c=20.0)
    assert Kp == pytest.approx(1.822, abs=5e-4)
    assert Ki == pytest.approx(0.020244, abs=5e-6)
    assert Kp / Ki == pytest.approx(90.0, rel=1e-12)  # 4 (tau_c + L) < T


def test_lambda_is_simc_without_the_integral_cap():
    # With tau_c = theta on E1, SIMC's cap does not bind, so lambda tuning gives the same PI.
    assert lambda_pi(1.0, 2.5, 1.47, 1.47) == pytest.approx(simc_pi(1.0, 2.5, 1.47, 1.47), rel=1e-12)
    # On the paper's plant at lambda = 20 s: Kp as SIMC, Ti = T (not 90 s).
    Kp, Ki, _ = lambda_pi(K, T, L, 20.0)
    assert Kp == pytest.approx(1.822, abs=5e-4)
    assert Kp / Ki == pytest.approx(T, rel=1e-12)


def _max_sensitivity(Kp, Ki, k, T, L):
    """Ms = max |1 / (1 + C G)| on a dense grid, the delay taken exactly (no Pade)."""
    w = np.logspace(-4, 2, 20000) / max(L, 1e-9)
    C = control.tf([Kp, Ki], [1.0, 0.0])
    G = control.tf([k], [T, 1.0])
    loop = (C * G)(1j * w) * np.exp(-1j * w * L)
    return float(np.max(np.abs(1.0 / (1.0 + loop))))


@pytest.mark.parametrize("tau", [0.1, 0.3, 0.5, 0.7])
def test_amigo_meets_its_design_robustness(tau):
    # Normalised time delay tau = L / (L + T) over the range the rule was fitted on.
    Tp, Lp = 1.0 - tau, tau
    Kp, Ki, _ = amigo_pi(1.0, Tp, Lp)
    # Fitted to the design Ms = 1.4; the closed-form approximation lands within 1.2-1.5 (1.22-1.40 here).
    assert 1.2 < _max_sensitivity(Kp, Ki, 1.0, Tp, Lp) < 1.5


def test_amigo_by_hand_on_the_paper_plant():
    # eq. (7.5) worked by hand for k = 3.8163, T = 156.46, L = 2.5:
    #   L T / (L + T)^2 = 391.15 / 25268.28 = 0.015480;  T / (k L) = 156.46 / 9.540750 = 16.39913
    #   K  = 0.15 / 3.8163 + (0.35 - 0.015480) * 16.39913 = 0.039305 + 5.485838 = 5.525143
    #   Ti = 0.875 + 13 * 2.5 * 24479.73 / (24479.73 + 4693.80 + 43.75) = 0.875 + 27.2302 = 28.1052
    Kp, Ki, _ = amigo_pi(K, T, L)
    assert Kp == pytest.approx(5.525143, abs=2e-6)
    assert Kp / Ki == pytest.approx(28.1052, abs=1e-4)


@pytest.mark.parametrize(("k", "T_", "L_", "Kp", "Ti"), [
    (1.0, 10.0, 1.0, 9.0, 10.0 / 3.0),     # R = 0.1, R L = 0.1: K = 9, Ti = L / 0.3
    (2.0, 4.0, 0.5, 3.6, 5.0 / 3.0),       # R = 0.5, R L = 0.25: K = 3.6
    (K, T, L, 14.75922, 8.333333),          # the paper's plant: 140.814 / 9.54075, 2.5 / 0.3
])
def test_ziegler_nichols_reaction_curve_table(k, T_, L_, Kp, Ti):
    got = ziegler_nichols_pi(k, T_, L_)
    assert got[0] == pytest.approx(Kp, rel=1e-6)
    assert got[0] / got[1] == pytest.approx(Ti, rel=1e-6)
    assert got[2] == 0.0


def test_perturbation_plants_use_the_half_rule():
    # Gp = 1/((s+1)(5s+1)(10s+1)): tau1 = 10 + 5/2, theta = 5/2 + 1 (by hand).
    gp = plant_foptd("perturbation", 1.0, 156.46, 0.0)
    assert (gp.k, gp.T, gp.L) == (1.0, 12.5, 3.5)
    series = plant_foptd("foptd_perturbed", K, T, L)  # lags T, 10, 5, 1 and delay L
    assert series.k == K and series.T == pytest.approx(T + 5.0) and series.L == pytest.approx(L + 11.0)


@pytest.mark.parametrize(("call", "match"), [
    (lambda: simc_pi(K, T, L, 0.0), r"controller.tau_c must be > 0"),
    (lambda: simc_pi(K, T, L, -5.0), r"controller.tau_c must be > 0"),
    (lambda: simc_pi(K, T, L, math.nan), r"controller.tau_c must be > 0"),
    (lambda: lambda_pi(K, T, L, 0.0), r"controller.tau_c must be > 0"),
    (lambda: amigo_pi(K, T, 0.0), r"plant.L must be > 0 s for this rule"),
    (lambda: ziegler_nichols_pi(K, T, 0.0), r"plant.L must be > 0 s for this rule"),
    (lambda: simc_pi(-1.0, T, L, 10.0), r"plant.k must be > 0"),
    (lambda: simc_pi(K, 0.0, L, 10.0), r"plant.T must be > 0"),
    (lambda: tuned_gains("magic", plant_foptd("foptd", K, T, L)), r"controller.rule must be one of"),
    (lambda: tuned_gains("amigo", plant_foptd("foptd", K, T, L), 10.0), r"controller.tau_c does not apply"),
    # the default tau_c = L on a delay-free model: it named tau_c = 0, a value the user never set
    (lambda: tuned_gains("simc", plant_foptd("foptd", K, T, 0.0)),
     r"controller.tau_c: SIMC's default \(tight\) tau_c is the model's delay L, and the model has L = 0 s"),
])
def test_bad_tuning_input_names_the_key(call, match):
    with pytest.raises(ConfigError, match=match):
        call()


# ------------------------------------------------------------------ as controller options
@pytest.mark.parametrize(("option", "rule"), [("pi_simc", "simc"), ("pi_lambda", "lambda"),
                                              ("pi_amigo", "amigo"), ("pi_zn", "ziegler_nichols")])
def test_options_follow_the_plant(option, rule, compose_cfg):
    from omegaconf import OmegaConf

    from valve_torchrl.controllers import controller_config

    gains = {}
    for over in ([], ["plant.k=2.0", "plant.T=100", "plant.L=5.0"]):
        cfg = compose_cfg("evaluate", [f"controller={option}", *over])
        typed = controller_config(OmegaConf.to_container(cfg.controller, resolve=True))
        assert isinstance(typed, TunedPIConfig) and typed.rule == rule
        pid = make_controller(typed, 0.1)
        gains[tuple(over)] = (pid.Kp, pid.Ki)
        expected = tuned_gains(rule, plant_foptd("foptd", cfg.plant.k, cfg.plant.T, cfg.plant.L))
        assert (pid.Kp, pid.Ki, pid.Kd) == pytest.approx(expected, rel=1e-15)
    assert len(set(gains.values())) == 2  # changing the plant changed the gains


def test_simc_option_reproduces_the_issue_run(app_cfg, tmp_path):
    cfg = app_cfg("evaluate", ["experiment=expt2_benchmark", "controller=pi_simc", "controller.tau_c=20",
                                   "figures=false"])
    metrics = run_evaluation(cfg, tmp_path)["pi_simc"]
    assert metrics["iae"] == pytest.approx(16500, rel=0.01)
    assert metrics["valve_travel"] == pytest.approx(480, rel=0.01)


def test_bad_tau_c_on_the_command_line_writes_nothing(app_cfg, tmp_path):
    with pytest.raises(ConfigError, match=r"controller.tau_c must be > 0"):
        run_evaluation(app_cfg("evaluate", ["controller=pi_simc", "controller.tau_c=-1", "figures=false"]),
                       tmp_path / "run")
    assert not (tmp_path / "run").exists() or not any((tmp_path / "run").iterdir())
