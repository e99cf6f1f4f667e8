"""Process discretisation against analytic solutions and python-control (SPEC section 1)."""

import math

import control
import numpy as np
import pytest
import torch

from valve_torchrl.controllers.base import OpenLoop
from valve_torchrl.plant.loop import LoopEngine, Plant
from valve_torchrl.plant.lti import split_delay
from valve_torchrl.plant.process import PERTURBATION_DEN

K, T = 3.8163, 156.46


def open_loop_step(kind, L, h, du, n_steps, y0=0.0, k=K):
    """Loop at rest at y0, then a constant command y0/k + du through a linear valve."""
    plant = Plant.build(kind, k, T, L, 0.0, 0.0, h, 1)
    gain = float(plant.dc_gain()[0])
    ctrl = OpenLoop(u=y0 / gain + du, dt=h)
    eng = LoopEngine(plant, ctrl, h)
    eng.reset(torch.tensor([y0]), torch.tensor([y0]))
    rec = eng.run(torch.zeros(1, n_steps, dtype=torch.float64))
    return np.arange(n_steps) * h, rec.y[0].numpy()


@pytest.mark.parametrize("L", [0.0, 0.025, 2.5])
@pytest.mark.parametrize("h", [0.1, 0.01])
def test_foptd_step_is_analytic(L, h):
    du = 10.0
    t, y = open_loop_step("foptd", L, h, du, int(round(300 / h)))
    # The command steps at t = 0 and is held: y(t) = k du (1 - e^{-(t-L)/T}) for t >= L, else 0.
    expected = np.where(t >= L, K * du * (1 - np.exp(-(t - L) / T)), 0.0)
    np.testing.assert_allclose(y, expected, rtol=1e-9, atol=1e-9 * K * du)


def test_delay_split_snaps_float_noise():
    m, d = split_delay(torch.tensor([2.5, 0.025, 0.1, 0.3], dtype=torch.float64), 0.1)
    assert m.tolist() == [25, 0, 1, 3]
    np.testing.assert_allclose(d.numpy(), [0.0, 0.025, 0.0, 0.0], atol=1e-15)


def test_perturbation_step_matches_python_control():
    h, du = 0.1, 5.0
    t, y = open_loop_step("perturbation", 0.0, h, du, 1200)
    gp = control.tf([1.0], list(PERTURBATION_DEN))
    _, y_ref = control.step_response(gp * du, T=t)
    np.testing.assert_allclose(y, y_ref, atol=1e-6 * du)


def test_series_step_matches_python_control_with_delay():
    h, du, L = 0.1, 5.0, 2.5
    t, y = open_loop_step("foptd_perturbed", L, h, du, 3000)
    g = control.tf([K], [T, 1.0]) * control.tf([1.0], list(PERTURBATION_DEN))
    # python-control has no delay: the delayed step response is the undelayed one shifted by L.
    _, y_free = control.step_response(g * du, T=t)
    shift = round(L / h)
    y_ref = np.concatenate([np.zeros(shift), y_free[:-shift]])
    np.testing.assert_allclose(y, y_ref, atol=1e-6 * K * du)


def test_perturbation_random_input_matches_sampled_python_control():
    """A random held input: the reference is python-control's exact ZOH sampling."""
    h, n = 0.1, 2000
    rng = np.random.default_rng(0)
    levels = rng.uniform(20, 80, size=n // 50).repeat(50)
    plant = Plant.build("perturbation", 1.0, T, 0.0, 0.0, 0.0, h, 1)

    class Replay(OpenLoop):
        def output(self, c, r_seen, y_meas):
            return r_seen  # feed the command through the reference channel

    eng = LoopEngine(plant, Replay(0.0, h), h)
    eng.reset(torch.tensor([0.0]), torch.tensor([0.0]))
    rec = eng.run(torch.tensor(levels[None], dtype=torch.float64))
    gd = control.sample_system(control.tf2ss(control.tf([1.0], list(PERTURBATION_DEN))), h, "zoh")
    _, y_ref = control.forced_response(gd, U=levels)
    np.testing.assert_allclose(rec.y[0].numpy(), y_ref, atol=1e-6 * 80)


def test_steady_state_start_is_at_rest():
    t, y = open_loop_step("foptd", 2.5, 0.1, 0.0, 500, y0=50.0)
    np.testing.assert_allclose(y, 50.0, rtol=1e-12)
    assert math.isclose(50.0 / K, 13.1017, rel_tol=1e-4)
