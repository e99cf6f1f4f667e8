"""The stiction valve against a hand-computed truth table (SPEC section 1)."""

import pytest
import torch

from valve_torchrl.plant.valve import slips, stiction_step

FS, FD = 8.4, 3.524

# (x_prev, u, expected x): worked by hand from x = u - fD if e > fS, u + fD if e < -fS, else x_prev.
TABLE = [
    (50.0, 50.0, 50.0),  # e = 0: sticks
    (50.0, 58.0, 50.0),  # e = 8.0 < fS: sticks
    (50.0, 58.4, 50.0),  # e == fS exactly: the boundary sticks (the paper's listing returns 0)
    (50.0, 41.6, 50.0),  # e == -fS exactly: sticks
    (50.0, 58.5, 54.976),  # e = 8.5 > fS: slips to u - fD
    (50.0, 41.5, 45.024),  # e = -8.5 < -fS: slips to u + fD
    (20.0, 100.0, 96.476),  # large opening
    (80.0, 150.0, 96.476),  # command above travel: clipped to 100 first, e = 20, then 100 - fD
    (95.0, 150.0, 95.0),  # clipped to 100: e = 5 <= fS, sticks
    (10.0, -30.0, 3.524),  # clipped to 0: e = -10 < -fS, slips to 0 + fD
]


@pytest.mark.parametrize(("x_prev", "u", "expected"), TABLE)
def test_truth_table(x_prev, u, expected):
    x = stiction_step(torch.tensor([x_prev], dtype=torch.float64), torch.tensor([u], dtype=torch.float64), FS, FD)
    torch.testing.assert_close(x, torch.tensor([expected], dtype=torch.float64), rtol=0, atol=1e-12)


def test_batched_per_element_friction_and_slip_predicate():
    x_prev = torch.tensor([50.0, 50.0, 50.0], dtype=torch.float64)
    u = torch.tensor([55.0, 55.0, 55.0], dtype=torch.float64)
    f_s = torch.tensor([8.4, 4.0, 0.0], dtype=torch.float64)
    f_d = torch.tensor([3.524, 1.0, 0.0], dtype=torch.float64)
    torch.testing.assert_close(stiction_step(x_prev, u, f_s, f_d),
                               torch.tensor([50.0, 54.0, 55.0], dtype=torch.float64))
    assert slips(x_prev, u, f_s).tolist() == [False, True, True]


def test_linear_valve_follows_command_within_travel():
    u = torch.linspace(-20, 120, 29, dtype=torch.float64)
    x = stiction_step(torch.full_like(u, 50.0), u, 0.0, 0.0)
    torch.testing.assert_close(x, u.clamp(0, 100))
