"""PI tuning rules from a first-order-plus-dead-time model ``k e^{-Ls} / (1 + T s)``.

What a plant engineer would deploy, from the same FOPTD model the paper's plant is written in.
Every rule returns the parallel-form gains ``(Kp, Ki, Kd)`` of ``PID`` (``Ki = Kp / Ti``; ``Kd = 0``
for a PI), with ``k`` in flow per % open, ``T`` and ``L`` in s, so ``Kp`` is in % per flow unit and
``Ki`` in % per flow unit per s.

- ``simc_pi``: Skogestad's SIMC rule (Skogestad 2003, "Simple analytic rules for model reduction
  and PID controller tuning", J. Process Control 13, 291-309):
  ``Kp = T / (k (tau_c + L))``, ``Ti = min(T, 4 (tau_c + L))``. ``tau_c`` is the desired
  closed-loop time constant; ``tau_c = L`` is Skogestad's "tight control" choice.
- ``lambda_pi``: lambda (IMC) tuning, ``Kp = T / (k (lambda + L))``, ``Ti = T`` (the IMC-PI of
  Rivera, Morari & Skogestad 1986 with the delay's first-order Taylor approximation, as Astrom &
  Hagglund 2006 give lambda tuning). It is SIMC without the ``4 (tau_c + L)`` cap on ``Ti``.
- ``amigo_pi``: AMIGO (Astrom & Hagglund 2006, "Advanced PID Control", eq. (7.5), p. 227; Astrom &
  Hagglund 2004, "Revisiting the Ziegler-Nichols step response method for PID control"):
  ``Kp = 0.15/k + (0.35 - L T/(L+T)^2) T/(k L)``, ``Ti = 0.35 L + 13 L T^2/(T^2 + 12 L T + 7 L^2)``.
- ``ziegler_nichols_pi``: the classic reference, Ziegler & Nichols (1942) "Optimum settings for
  automatic controllers", the process-reaction-curve method: with the apparent dead time ``L`` and
  the reaction rate ``R = k / T`` of the open-loop step, ``Kp = 0.9 / (R L)`` and the reset rate
  ``0.3 / L`` repeats per unit time, i.e. ``Ti = L / 0.3 = 3.33 L``. (Astrom & Hagglund's table
  rounds ``Ti`` to ``3 L``; we keep the original paper's ``0.3 / L``.)

**Plants without a FOPTD form.** ``loop_perturbation`` (``Gp = 1/((s+1)(5s+1)(10s+1))``) and the
series ``foptd_perturbed`` have no FOPTD form; ``plant_foptd`` reduces them with Skogestad's half
rule (Skogestad 2003, section 3.1): the largest time constant keeps half of the second largest, the
other half and every smaller lag go into the effective delay. ``Gp`` becomes ``k = 1``,
``T = 12.5`` s, ``L = 3.5`` s; FOPTD·Gp becomes ``T = T + 5`` s and ``L = L + 11`` s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from valve_torchrl.config import ConfigError

__all__ = [
    "FOPTD",
    "RULES",
    "amigo_pi",
    "half_rule",
    "lambda_pi",
    "plant_foptd",
    "simc_pi",
    "tuned_gains",
    "ziegler_nichols_pi",
]

# The lags of the loop perturbation Gp(s) = 1/((s+1)(5s+1)(10s+1)), s (plant.process.PERTURBATION_DEN).
PERTURBATION_LAGS = (10.0, 5.0, 1.0)


@dataclass(frozen=True)
class FOPTD:
    """A first-order-plus-dead-time model ``k e^{-L s} / (1 + T s)``.

    Attributes
    ----------
    k : float
        Static gain, flow per % open (``> 0``).
    T : float
        Time constant, s (``> 0``).
    L : float
        Delay (dead time), s (``>= 0``).
    """

    k: float
    T: float
    L: float


def _check_model(k: float, T: float, L: float, *, need_delay: bool = False, key: str = "plant") -> None:
    for name, value in (("k", k), ("T", T), ("L", L)):
        if not math.isfinite(value):
            raise ConfigError(f"{key}.{name} must be finite, got {value!r}")
    if not k > 0:
        raise ConfigError(f"{key}.k must be > 0 (flow per % open) for a tuning rule, got {k!r}")
    if not T > 0:
        raise ConfigError(f"{key}.T must be > 0 s, got {T!r}")
    if need_delay and not L > 0:
        raise ConfigError(f"{key}.L must be > 0 s for this rule (it divides by the delay), got {L!r}")
    if not L >= 0:
        raise ConfigError(f"{key}.L must be >= 0 s, got {L!r}")


def _check_tau_c(tau_c: float, key: str) -> None:
    if not (math.isfinite(tau_c) and tau_c > 0):
        raise ConfigError(f"{key} must be > 0 s (the desired closed-loop time constant), got {tau_c!r}")


def simc_pi(k: float, T: float, L: float, tau_c: float, *, key: str = "controller.tau_c") -> tuple[float, float, float]:
    """SIMC PI (Skogestad 2003): ``Kp = T / (k (tau_c + L))``, ``Ti = min(T, 4 (tau_c + L))``.

    Parameters
    ----------
    k, T, L : float
        The FOPTD model (flow per %, s, s).
    tau_c : float
        Desired closed-loop time constant, s (``> 0``).
    key : str
        The config key of ``tau_c``, named in the error for a bad value.

    Returns
    -------
    (Kp, Ki, Kd) : tuple of float
        Parallel-form gains: % per flow unit, % per flow unit per s, and 0.
    """
    _check_model(k, T, L)
    _check_tau_c(tau_c, key)
    Kp = T / (k * (tau_c + L))
    Ti = min(T, 4.0 * (tau_c + L))
    return Kp, Kp / Ti, 0.0


def lambda_pi(k: float, T: float, L: float, lam: float, *, key: str = "controller.tau_c") -> tuple[float, float, float]:
    """Lambda (IMC) PI: ``Kp = T / (k (lam + L))``, ``Ti = T``.

    ``lam`` is the desired closed-loop time constant, s (``> 0``); see ``simc_pi`` for the rest.
    """
    _check_model(k, T, L)
    _check_tau_c(lam, key)
    Kp = T / (k * (lam + L))
    return Kp, Kp / T, 0.0


def amigo_pi(k: float, T: float, L: float) -> tuple[float, float, float]:
    """AMIGO PI (Astrom & Hagglund 2006, eq. (7.5)); needs ``L > 0``.

    ``Kp = 0.15/k + (0.35 - L T/(L+T)^2) T/(k L)``,
    ``Ti = 0.35 L + 13 L T^2 / (T^2 + 12 L T + 7 L^2)``.
    """
    _check_model(k, T, L, need_delay=True)
    Kp = 0.15 / k + (0.35 - L * T / (L + T) ** 2) * T / (k * L)
    Ti = 0.35 * L + 13.0 * L * T**2 / (T**2 + 12.0 * L * T + 7.0 * L**2)
    return Kp, Kp / Ti, 0.0


def ziegler_nichols_pi(k: float, T: float, L: float) -> tuple[float, float, float]:
    """Ziegler-Nichols (1942) reaction-curve PI; needs ``L > 0``.

    With the reaction rate ``R = k / T``: ``Kp = 0.9 / (R L)``, ``Ti = L / 0.3``.
    """
    _check_model(k, T, L, need_delay=True)
    Kp = 0.9 * T / (k * L)
    return Kp, Kp * 0.3 / L, 0.0


def half_rule(k: float, lags: Sequence[float], delay: float = 0.0, inverse_zeros: Sequence[float] = ()) -> FOPTD:
    """Skogestad's half rule: a FOPTD model of ``k e^{-delay s} prod(-z s + 1) / prod(tau_i s + 1)``.

    The largest lag ``tau_1`` keeps half of the second largest ``tau_2``; the effective delay is
    ``delay + tau_2 / 2 + sum(smaller lags) + sum(inverse-response zeros)`` (Skogestad 2003,
    section 3.1, rules T1 and T2; left-half-plane zeros are not handled here).

    Parameters
    ----------
    k : float
        Static gain.
    lags : sequence of float
        Time constants ``tau_i > 0``, s, in any order (at least one).
    delay : float
        Pure delay, s.
    inverse_zeros : sequence of float
        Time constants ``z > 0`` of right-half-plane numerator terms ``(-z s + 1)``, s.
    """
    taus = sorted((float(t) for t in lags), reverse=True)
    if not taus or min(taus) <= 0:
        raise ValueError(f"half_rule needs at least one positive lag, got {list(lags)}")
    if any(z <= 0 for z in inverse_zeros):
        raise ValueError(f"inverse-response zeros must be positive time constants, got {list(inverse_zeros)}")
    second = taus[1] if len(taus) > 1 else 0.0
    return FOPTD(k=float(k), T=taus[0] + second / 2.0,
                 L=float(delay) + second / 2.0 + sum(taus[2:]) + sum(map(float, inverse_zeros)))


def plant_foptd(kind: str, k: float, T: float, L: float) -> FOPTD:
    """The FOPTD model a tuning rule reads for a plant config (``plant.kind``, ``plant.k``, ``.T``, ``.L``).

    ``foptd`` is its own model; ``perturbation`` (Gp, unit gain, no delay: ``k`` and ``L`` do not
    apply) and ``foptd_perturbed`` (FOPTD·Gp) are reduced by ``half_rule``.
    """
    from valve_torchrl.plant.process import PROCESS_KINDS

    if kind == "foptd":
        return FOPTD(float(k), float(T), float(L))
    if kind == "perturbation":
        return half_rule(1.0, PERTURBATION_LAGS)
    if kind == "foptd_perturbed":
        return half_rule(float(k), (float(T), *PERTURBATION_LAGS), delay=float(L))
    raise ConfigError(f"plant.kind must be one of {PROCESS_KINDS}, got {kind!r}")


def _simc(model: FOPTD, tau_c, key):
    if tau_c is None and not model.L > 0:  # the "tight" default tau_c = L needs a delay
        raise ConfigError(f"{key}: SIMC's default (tight) tau_c is the model's delay L, and the model has "
                          f"L = {model.L:g} s; set {key} > 0 s")
    return simc_pi(model.k, model.T, model.L, model.L if tau_c is None else tau_c, key=key)


def _lambda(model: FOPTD, tau_c, key):
    return lambda_pi(model.k, model.T, model.L, model.T if tau_c is None else tau_c, key=key)


def _amigo(model: FOPTD, tau_c, key):
    return amigo_pi(model.k, model.T, model.L)


def _zn(model: FOPTD, tau_c, key):
    return ziegler_nichols_pi(model.k, model.T, model.L)


# rule name -> (model, tau_c or None, key) -> gains. ``tau_c = None`` takes the rule's default:
# SIMC's "tight" tau_c = L (Skogestad 2003), lambda = T (closed loop as fast as the open loop).
RULES = {"simc": _simc, "lambda": _lambda, "amigo": _amigo, "ziegler_nichols": _zn}


def tuned_gains(rule: str, model: FOPTD, tau_c: float | None = None, *, key: str = "controller.tau_c") -> tuple[float, float, float]:
    """``(Kp, Ki, Kd)`` of a named rule (``RULES``) for ``model``; ``tau_c`` for simc and lambda."""
    if rule not in RULES:
        raise ConfigError(f"controller.rule must be one of {sorted(RULES)}, got {rule!r}")
    if tau_c is not None and rule in ("amigo", "ziegler_nichols"):
        raise ConfigError(f"{key} does not apply to the {rule} rule (it has no tuning parameter); leave it null")
    return RULES[rule](model, tau_c, key)


def make_tuned_pi(cfg):
    """The ``PID`` (with ``Kd = 0``) of a ``config.TunedPIConfig``: gains from its rule and plant."""
    from valve_torchrl.controllers.pid import PID

    model = plant_foptd(cfg.plant_kind, cfg.k, cfg.T, cfg.L)
    Kp, Ki, Kd = tuned_gains(cfg.rule, model, cfg.tau_c)
    return PID(Kp, Ki, Kd, cfg.N, cfg.dt, cfg.saturate, cfg.anti_windup, cfg.u_min, cfg.u_max)
