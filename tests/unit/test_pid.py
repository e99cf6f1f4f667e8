"""The PID in the loop against python-control's continuous closed loop (SPEC section 2)."""

import control
import numpy as np
import pytest
import torch

from valve_torchrl.config import OpenLoopConfig, PIDConfig, PlantConfig, ValveConfig
from valve_torchrl.controllers import make_controller
from valve_torchrl.controllers.pid import PID
from valve_torchrl.plant.signals import Disturbances, Waveform
from valve_torchrl.simulation import make_plant, simulate

K, T = 3.8163, 156.46


@pytest.mark.parametrize("h", [0.1, 0.05])
def test_closed_loop_step_matches_feedback(h):
    y0, step = 40.0, 20.0
    plant = make_plant(PlantConfig(L=0.0), ValveConfig(fS=0.0, fD=0.0), h)
    pid = make_controller(PIDConfig(dt=h), h)
    res = simulate(plant, pid, Waveform.constant(y0 + step), Disturbances(), h=h, duration=1500.0,
                   seed=0, y0=y0)
    t, y = res.trace["t"][0], res.trace["y"][0]
    cl = control.feedback(pid.transfer_function() * control.tf([K], [T, 1.0]), 1)
    _, y_ref = control.step_response(cl, T=t)
    assert np.max(np.abs((y - y0) - step * y_ref)) < 0.01 * step


def test_transfer_function_is_parallel_form_with_filter():
    pid = PID(Kp=0.3631, Ki=0.0045, Kd=-1.72, N=0.0114, dt=0.1)
    s = 1j * np.array([1e-3, 1e-2, 1e-1, 1.0])
    expected = 0.3631 + 0.0045 / s + -1.72 * 0.0114 / (1 + 0.0114 / s)
    np.testing.assert_allclose(pid.transfer_function()(s), expected, rtol=1e-12)


def test_saturation_with_anti_windup_stays_in_range_and_recovers_faster():
    h = 0.1
    plant_cfg, valve = PlantConfig(), ValveConfig()
    ref = Waveform(times=(0.0, 600.0), values=(100.0, 20.0))
    out = {}
    for aw in (False, True):
        ctrl = make_controller(PIDConfig(dt=h, saturate=True, anti_windup=aw, u_max=30.0), h)
        res = simulate(make_plant(plant_cfg, valve, h), ctrl, ref, Disturbances(), h=h, duration=1200.0,
                       seed=0, y0=20.0)
        assert res.trace["u"].max() <= 30.0 + 1e-12 and res.trace["u"].min() >= 0.0
        out[aw] = res
    # Without anti-windup the integral winds up while saturated at r = 100 (unreachable at u = 30)
    # and the loop stays open after the drop to 20; with clamping it comes down sooner.
    assert out[True].metrics["iae"][0] < out[False].metrics["iae"][0]


def test_open_loop_holds_the_command():
    h = 0.1
    res = simulate(make_plant(PlantConfig(), ValveConfig(), h), make_controller(OpenLoopConfig(u=30.0, dt=h), h),
                   Waveform.constant(50.0), Disturbances(), h=h, duration=100.0, seed=0)
    np.testing.assert_allclose(res.trace["u"], 30.0)
    # At rest at 50 (x = 13.1) the command 30 slips the valve once, to 30 - fD.
    np.testing.assert_allclose(res.trace["x"][0, 1:], 30.0 - 3.524, rtol=1e-12)
    torch.testing.assert_close(torch.tensor(res.metrics["valve_reversals"]), torch.tensor([0.0], dtype=torch.float64))
