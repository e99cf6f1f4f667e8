"""Build the loop's parts from configs and run a closed-loop simulation with its metrics.

``simulate`` is what the evaluation app, the stability analysis and the benchmarks call. It draws
every disturbance once per run (one generator per source, so controllers run with the same seed see
the same realisation), then advances the ``LoopEngine`` in segments of ``segment_steps`` so that a
2-million-step run at batch 256 needs no 2-million-column tensors.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import torch

from valve_torchrl.config import (
    ConfigError,
    GaussianConfig,
    NoiseConfig,
    PlantConfig,
    ReferenceConfig,
    ValveConfig,
    check_multiple,
)
from valve_torchrl.controllers.policy import valve_mismatch
from valve_torchrl.plant.loop import Controller, LoopEngine, Plant
from valve_torchrl.plant.metrics import MetricsAccumulator
from valve_torchrl.plant.signals import (
    Disturbances,
    HeldGaussian,
    Vibration,
    Waveform,
    source_generator,
)
from valve_torchrl.plant.valve import TRAVEL_MAX

log = logging.getLogger(__name__)

__all__ = [
    "SimResult",
    "make_disturbances",
    "make_plant",
    "make_reference",
    "resolve_device",
    "simulate",
]

TRACE_COLUMNS = ("t", "reference", "y", "error", "u", "x", "y_true", "reference_seen")


def resolve_device(name: str) -> torch.device:
    """``cpu``, ``cuda`` or ``auto`` (CUDA when present)."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def make_plant(plant: PlantConfig, valve: ValveConfig, h: float, batch: int = 1, device="cpu") -> Plant:
    """The batched plant of a config (every batch element alike), its valve as ``valve.clip`` and
    ``valve.boundary`` read it."""
    return Plant.build(plant.kind, plant.k, plant.T, plant.L, valve.fS, valve.fD, h, batch, device=device,
                       clip=valve.clip, boundary=valve.boundary)


def make_reference(ref: ReferenceConfig) -> Waveform:
    return Waveform(times=tuple(map(float, ref.times)), values=tuple(map(float, ref.values)),
                    kind=ref.kind, scale=float(ref.scale))


def _gaussian(g: GaussianConfig | None) -> HeldGaussian | None:
    return None if g is None else HeldGaussian(mean=g.mean, sigma=g.sigma, rate_hz=g.rate_hz)


def make_disturbances(noise: NoiseConfig) -> Disturbances:
    vib = noise.vibration
    return Disturbances(
        reference=_gaussian(noise.reference),
        plant_input=_gaussian(noise.plant_input),
        plant_output=_gaussian(noise.plant_output),
        vibration=None if vib is None else Vibration(tuple(vib.amplitudes), vib.f_min_hz, vib.f_max_hz),
    )


@dataclass
class SimResult:
    """A simulation's trace (decimated to ``trace_every``) and its metrics.

    Attributes
    ----------
    trace : dict[str, np.ndarray]
        ``TRACE_COLUMNS``, each shape ``(B, N_rows)``; ``t`` in s, flows in flow units, ``u`` and
        ``x`` in %. ``error`` is the clean reference minus the measured flow.
    metrics : dict[str, np.ndarray]
        SPEC section 3 metrics, each shape ``(B,)``.
    """

    trace: dict[str, np.ndarray]
    metrics: dict[str, np.ndarray]


def simulate(
    plant: Plant,
    controller: Controller,
    reference: Waveform,
    disturbances: Disturbances,
    *,
    h: float,
    duration: float,
    seed: int,
    y0: float | None = None,
    step_response: bool = False,
    trace_dt: float | None = None,
    segment_steps: int = 50_000,
    shared_noise: bool = False,
    trace: bool = True,
) -> SimResult:
    """Run the closed loop for ``duration`` seconds at step ``h``.

    Parameters
    ----------
    plant, controller : Plant, Controller
        The batch size ``B`` is the plant's; with ``B > 1`` each element gets its own noise draw
        (seeds as the batch), unless ``shared_noise``.
    reference : Waveform
        The clean reference; the controller sees it plus the ``reference`` disturbance.
    y0 : float, optional
        Initial flow; ``None`` starts at rest at ``reference(0)``.
    step_response : bool
        Compute overshoot, settling and rise time, from ``y0`` to the final reference value.
    shared_noise : bool
        Give every batch element the one realisation that a ``B = 1`` run with this seed sees
        (controllers as the batch: the frontier). Off by default, so seeds stay the batch.
    trace : bool
        Keep the decimated trace; off, ``SimResult.trace`` is empty (metrics only, less memory).
    """
    n_steps = check_multiple(duration, h, "sim.duration")
    every = 1 if trace_dt is None else check_multiple(trace_dt, h, "sim.trace_dt")
    seg = max(every, (segment_steps // every) * every)
    B, dtype, device = plant.batch, plant.f_s.dtype, plant.f_s.device
    gens = {name: source_generator(seed, name) for name in Disturbances.SOURCES}
    drawn = {k: v.to(device) for k, v in disturbances.draw(gens, 1 if shared_noise else B, n_steps, h, dtype).items()}
    if shared_noise:
        drawn = {k: v.expand(B, -1) for k, v in drawn.items()}

    r0 = reference(torch.zeros(1, dtype=dtype, device=device)).expand(B)
    y_init = r0.clone() if y0 is None else torch.full((B,), float(y0), dtype=dtype, device=device)
    if plant.clip:  # a clipping valve cannot rest past its travel (the training env caps its draws the same way)
        cap = plant.dc_gain() * TRAVEL_MAX
        past = (y_init > cap * (1 + 1e-9)) | (y_init < 0)  # the discrete gain is k to rounding
        if bool(past.any()):
            i = int(past.nonzero()[0, 0])
            raise ConfigError(f"sim.y0: the loop starts at rest at y0 = {float(y_init[i]):g} (the reference at t = 0 "
                              f"when sim.y0 is null), where the valve would sit at y0 / gain = "
                              f"{float(y_init[i] / plant.dc_gain()[i]):g} %, past its travel [0, 100] %: start at "
                              f"most at gain x 100 = {float(cap[i]):g}, or on the unclipped valve (valve.clip=false)")
    other_valve = valve_mismatch(controller, plant.clip, plant.boundary)
    if other_valve:  # allowed (a study reads a policy on both valves), never silent
        log.warning("%s", other_valve)
    engine = LoopEngine(plant, controller, h)
    engine.reset(y_init, r0)
    r_end = reference(torch.full((1,), (n_steps - 1) * h, dtype=dtype, device=device)).expand(B)
    acc = MetricsAccumulator(
        h, n_steps, engine.x.clone(), engine.u.clone(),
        step_from=y_init if step_response else None, step_to=r_end if step_response else None,
    )
    rows: dict[str, list[torch.Tensor]] = {c: [] for c in TRACE_COLUMNS}
    for start in range(0, n_steps, seg):
        steps = torch.arange(start, min(start + seg, n_steps), device=device)
        r = reference(steps.to(dtype) * h).expand(B, -1)
        d_ref, d_in, d_out = disturbances.at(drawn, steps, h)
        r_seen = r if d_ref is None else r + d_ref
        rec = engine.run(r_seen, d_in, d_out)
        acc.update(r, rec.y, rec.u, rec.x)
        if not trace:
            continue
        keep = slice(None, None, every)
        for name, val in (
            ("t", (steps.to(dtype) * h).expand(B, -1)), ("reference", r), ("y", rec.y),
            ("error", r - rec.y), ("u", rec.u), ("x", rec.x), ("y_true", rec.y_true),
            ("reference_seen", r_seen),
        ):
            # A copy: a strided view would keep the whole segment's storage alive.
            rows[name].append(val[:, keep].to("cpu", copy=True))
    traces = {k: torch.cat(v, 1).numpy() for k, v in rows.items()} if trace else {}
    metrics = {k: v.cpu().numpy() for k, v in acc.result().items()}
    return SimResult(trace=traces, metrics=metrics)
