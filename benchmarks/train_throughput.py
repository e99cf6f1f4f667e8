"""Gradient updates/s at batch 64 with the paper's networks, lever by lever, and frames/s in training.

In one run, on the same replay contents:

- ``plain_torchrl``: the reference, a straightforward loop over TorchRL's pieces:
  ``TensorDictReplayBuffer.sample``, eager ``DDPGLoss``, two ``Adam`` optimisers and
  ``SoftUpdate.step``;
- the levers, added one at a time: fused Adam (one optimiser, two groups), the fused soft update
  (one ``_foreach_lerp_``), one ``rb.sample`` per block of updates (through the buffer's
  ``RandomSampler``), ``torch.compile`` of the loss forward and backward (guards on tensors only),
  Inductor's C++ wrapper, and ``FusedAdamStep`` with ``clip_grad_norms_`` (Adam's fused kernel
  and the gradient clipping without their per-call Python bookkeeping): the project's fast path;
- ``public path``: ``agent.fast_path=false``, what training runs on a torch release the private
  ops were not tested on: ``Adam.step``, TorchRL's ``SoftUpdate``, ``clip_grad_norm_``, one
  ``rb.sample`` per update and Dynamo's default guards (compiled, C++ wrapper), the same numbers;
- ``project``: ``agents.builder.make_update`` as training uses it, at the machine's 2 threads
  and at training's default of 1 (these tiny networks lose more to thread hand-offs than they
  gain), with ``plain_torchrl`` at 1 thread too, so that each figure has its reference;
- the variants are built first and then timed in turn within each repeat (medians of 7), so that
  a drifting load on a shared machine hits them alike;
- ``training``: frames/s and updates/s of ``train_stage`` on grade I.1 at UTD 1 and at the default
  UTD, at the config's torch threads (1), compile warm.

Per algorithm (``algo=ddpg|td3|sac``, ``--only algorithms`` runs this part alone and writes
``results/train_throughput_algorithms.json``): the project's update (``make_agent`` and
``make_update`` on the fast path, compiled, the replay drawn in blocks) beside a plain TorchRL
loop for the same loss, as TorchRL's ``sota-implementations`` write it (``rb.sample`` per
update, the eager loss, one ``Adam`` per network, ``clip_grad_norm_``, ``SoftUpdate``; TD3 with
its delayed actor and target update, SAC with one backward of the three losses), both at
training's 1 thread and interleaved, on the same replay contents and the paper's networks.

Target (SPEC section 6): >= 1000 updates/s on 2 cores; references on this machine class:
Stable-Baselines3 DDPG about 450/s, a plain TorchRL DDPGLoss loop about 375/s.
"""

from __future__ import annotations

import argparse
import contextlib
import tempfile
import time

import torch
from _common import interleaved_times, setup, verdict, write_results
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.objectives import SoftUpdate

from valve_torchrl.agents.builder import DDPG_KEYS, UpdatePhase, make_agent, make_update, update_fn
from valve_torchrl.agents.ddpg import make_actor, make_critic, make_loss
from valve_torchrl.agents.sac import make_sac_actor, make_sac_loss
from valve_torchrl.agents.td3 import make_td3_loss
from valve_torchrl.config import (
    ALGO_SCHEMAS,
    AgentConfig,
    ExplorationConfig,
    GradeConfig,
    TrainConfig,
    ValveConfig,
)
from valve_torchrl.envs.valve_env import ValveEnv
from valve_torchrl.training.replay import replay_updates
from valve_torchrl.training.stage import StageSpec, train_stage

N_UPDATES = 1000
REPEATS = 7  # interleaved: each repeat runs every variant once
BATCH = 64


def _replay(n: int = 50_000) -> TensorDictReplayBuffer:
    g = torch.Generator().manual_seed(0)
    data = TensorDict({
        "observation": torch.randn(n, 3, generator=g), "action": torch.rand(n, 1, generator=g) * 2 - 1,
        ("next", "observation"): torch.randn(n, 3, generator=g), ("next", "reward"): torch.rand(n, 1, generator=g),
        ("next", "done"): torch.zeros(n, 1, dtype=torch.bool), ("next", "terminated"): torch.zeros(n, 1, dtype=torch.bool),
    }, [n])
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(n))  # RandomSampler, as training builds it
    rb.extend(data)
    return rb


def _nets():
    torch.manual_seed(0)
    spec = ValveEnv(batch_size=[1]).action_spec_unbatched
    actor, critic = make_actor(spec, [3], "tanh"), make_critic([50, 25], 25)
    loss, fused_soft = make_loss(actor, critic, 0.9, 1e-3, fast_path=True)
    ap = list(loss.actor_network_params.values(True, True))
    cp = list(loss.value_network_params.values(True, True))
    return loss, fused_soft, ap, cp


def _plain_loop(rb):
    """Everything as TorchRL's examples write it."""
    loss, _, ap, cp = _nets()
    soft = SoftUpdate(loss, tau=1e-3)
    oa, oc = torch.optim.Adam(ap, lr=1e-4), torch.optim.Adam(cp, lr=1e-3)

    def step():
        out = loss(rb.sample(BATCH))
        (out["loss_actor"] + out["loss_value"]).backward()
        torch.nn.utils.clip_grad_norm_(ap, 1.0)
        torch.nn.utils.clip_grad_norm_(cp, 1.0)
        oa.step(), oc.step(), oa.zero_grad(), oc.zero_grad()
        soft.step()

    return step


def _lever_loop(rb, *, fused_adam: bool, fused_soft: bool, block: bool, compile: bool, cpp_wrapper: bool = False,
                short_adam: bool = False, tensor_guards: bool = True):
    """One update with the given levers; ``short_adam`` also clips in one pass (the fast path's pair)."""
    loss, fsoft, ap, cp = _nets()
    soft = fsoft if fused_soft else SoftUpdate(loss, tau=1e-3)
    if fused_adam:
        optim = torch.optim.Adam([{"params": ap, "lr": 1e-4}, {"params": cp, "lr": 1e-3}], fused=True)
    else:
        optim = _TwoAdam(ap, cp)
    names = ("loss_actor", "loss_value")
    phase = UpdatePhase(forward=loss, loss_names=names, clip=[ap, cp])
    update = update_fn((phase,), names, DDPG_KEYS, optim, soft, 1.0, compile=compile, tensor_guards=tensor_guards,
                       fused_clip=short_adam, fused_adam_step=short_adam, cpp_wrapper=cpp_wrapper)
    # As training draws them: a block of 125 updates (utd 0.25 of a 500-frame collector batch) at once,
    # or one rb.sample per update.
    state = {"it": iter(())}

    def step():
        try:
            next(state["it"])
        except StopIteration:
            state["it"] = replay_updates(rb, update, 125, BATCH, DDPG_KEYS, blocks=block)
            next(state["it"])

    return step


class _TwoAdam:
    """Two plain Adam optimisers behind one ``step``/``zero_grad`` (the lever's baseline)."""

    def __init__(self, ap, cp):
        self.opts = (torch.optim.Adam(ap, lr=1e-4), torch.optim.Adam(cp, lr=1e-3))

    def step(self):
        for o in self.opts:
            o.step()

    def zero_grad(self, set_to_none=True):
        for o in self.opts:
            o.zero_grad(set_to_none=set_to_none)


@contextlib.contextmanager
def _torch_threads(threads: int):
    """Torch at ``threads`` threads inside the block, restored afterwards."""
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _at_threads(step, threads: int):
    """The same update with torch at ``threads`` threads."""

    def run():
        with _torch_threads(threads):
            step()

    return run


def _rates(steps: dict, n: int = N_UPDATES, repeats: int = REPEATS) -> dict:
    """Updates/s of each variant, ``n`` updates per timed call, the variants interleaved."""
    times = interleaved_times({name: (lambda s=s: [s() for _ in range(n)]) for name, s in steps.items()}, repeats)
    return {name: {"updates_per_s": n / t["median_s"], "ms_per_update": 1e3 * t["median_s"] / n, "timing": t}
            for name, t in times.items()}


def _plain_algorithm_loop(rb, algo: str):
    """One update of ``algo`` as TorchRL's sota-implementations write it, on the paper's networks."""
    torch.manual_seed(0)
    spec = ValveEnv(batch_size=[1]).action_spec_unbatched
    if algo == "ddpg":
        return _plain_loop(rb)
    critics = [make_critic([50, 25], 25) for _ in range(2)]
    if algo == "td3":
        actor = make_actor(spec, [3], "tanh")
        loss, soft = make_td3_loss(actor, critics, spec, 0.9, 1e-3, policy_noise=0.2, noise_clip=0.5, fast_path=False)
    else:
        actor = make_sac_actor(spec, [3], "tanh", 3)
        loss, soft = make_sac_loss(actor, critics, spec, 0.9, 1e-3, alpha_init=1.0, fixed_alpha=False,
                                   target_entropy=None, fast_path=False)
    ap, cp = list(loss.actor_network_params.values(True, True)), list(loss.qvalue_network_params.values(True, True))
    oa, oc = torch.optim.Adam(ap, lr=1e-4), torch.optim.Adam(cp, lr=1e-3)
    o_alpha = torch.optim.Adam([loss.log_alpha], lr=3e-4) if algo == "sac" else None
    counter = [0]

    def td3_step():  # sota-implementations/td3/td3.py: critic every update, actor and targets every 2nd
        counter[0] += 1
        sample = rb.sample(BATCH)
        q_loss, _ = loss.value_loss(sample)
        q_loss.backward()
        torch.nn.utils.clip_grad_norm_(cp, 1.0)
        oc.step(), oc.zero_grad()
        if counter[0] % 2 == 0:
            actor_loss, _ = loss.actor_loss(sample)
            actor_loss.backward()
            torch.nn.utils.clip_grad_norm_(ap, 1.0)
            oa.step(), oa.zero_grad()
            soft.step()

    def sac_step():  # sota-implementations/sac/sac.py: one backward of the three losses
        out = loss(rb.sample(BATCH))
        (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()
        torch.nn.utils.clip_grad_norm_(ap, 1.0)
        torch.nn.utils.clip_grad_norm_(cp, 1.0)
        for o in (oa, oc, o_alpha):
            o.step(), o.zero_grad()
        soft.step()

    return td3_step if algo == "td3" else sac_step


def _project_algorithm_loop(rb, algo: str):
    """One update of ``algo`` as training runs it: ``make_agent`` + ``make_update``, fast path, compiled."""
    torch.manual_seed(0)
    spec = ValveEnv(batch_size=[1]).action_spec_unbatched
    agent = make_agent(AgentConfig(), ExplorationConfig(), spec, fast_path=True, algo=ALGO_SCHEMAS[algo](), obs_dim=3)
    update = make_update(agent, 1.0, True)
    state = {"it": iter(())}

    def step():
        try:
            next(state["it"])
        except StopIteration:
            state["it"] = replay_updates(rb, update, 125, BATCH, agent.in_keys, blocks=True)
            next(state["it"])

    return step


def algorithms(rb, threads: int) -> dict:
    """Updates/s of each algorithm, the project's update beside the plain TorchRL loop, interleaved."""
    steps, first_call = {}, {}
    for algo in ALGO_SCHEMAS:
        for kind, build in (("plain TorchRL", _plain_algorithm_loop), ("project", _project_algorithm_loop)):
            name = f"{algo}: {kind}, {threads} thread"
            with _torch_threads(threads):
                t0 = time.perf_counter()
                step = build(rb, algo)
                step()  # the first call compiles
                first_call[name] = time.perf_counter() - t0
            steps[name] = _at_threads(step, threads)
    results = _rates(steps)
    summary = {}
    print(f"{'algorithm, variant':32s} {'updates/s':>10s} {'ms/update':>10s} {'first call s':>13s}")
    for name in steps:
        results[name]["first_call_s"] = first_call[name]
        r = results[name]
        print(f"{name:32s} {r['updates_per_s']:10.0f} {r['ms_per_update']:10.3f} {first_call[name]:13.1f}")
    for algo in ALGO_SCHEMAS:
        project = results[f"{algo}: project, {threads} thread"]["updates_per_s"]
        plain = results[f"{algo}: plain TorchRL, {threads} thread"]["updates_per_s"]
        summary[algo] = {"updates_per_s": project, "plain_torchrl_updates_per_s": plain, "speedup_vs_plain": project / plain}
        print(f"{algo}: project {project:.0f}/s, plain TorchRL {plain:.0f}/s ({project / plain:.2f}x)")
    results["summary"] = summary
    results["threads"] = threads
    return results


def _training(utd: float, episodes: int = 100) -> dict:
    cfg = TrainConfig()  # grade I.1's plant, as the app composes grade=I_1
    cfg.grade = GradeConfig(name="I_1", L=0.1, friction=0.1, episodes=episodes)
    cfg.plant.L = cfg.grade.L
    cfg.valve = ValveConfig(fS=ValveConfig().fS * 0.1, fD=ValveConfig().fD * 0.1)
    cfg.agent.utd = utd
    cfg.train.progress = False
    cfg.logger.kind = "none"
    cfg.train.validate_every = 10_000
    spec = StageSpec("bench", cfg, episodes)
    # At the config's threads, as run_training sets them (1 by default).
    with _torch_threads(cfg.threads or torch.get_num_threads()), tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        res = train_stage(spec, d)
        wall = time.perf_counter() - t0
    return {"utd": utd, "threads": cfg.threads, "episodes": res.episodes, "frames": res.frames, "updates": res.updates, "wall_s": wall,
            "frames_per_s": res.frames / wall, "updates_per_s": res.updates / wall}


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=("all", "levers", "algorithms"), default="all")
    only = parser.parse_args().only
    setup()
    rb = _replay()
    if only in ("all", "algorithms"):
        write_results("train_throughput_algorithms", algorithms(rb, TrainConfig().threads))
        if only == "algorithms":
            return {}
    levers = [
        ("project structure, no levers", dict(fused_adam=False, fused_soft=False, block=False, compile=False)),
        ("+ fused Adam", dict(fused_adam=True, fused_soft=False, block=False, compile=False)),
        ("+ fused soft update", dict(fused_adam=True, fused_soft=True, block=False, compile=False)),
        ("+ rb.sample per block", dict(fused_adam=True, fused_soft=True, block=True, compile=False)),
        ("+ torch.compile", dict(fused_adam=True, fused_soft=True, block=True, compile=True)),
        ("+ C++ wrapper", dict(fused_adam=True, fused_soft=True, block=True, compile=True, cpp_wrapper=True)),
        ("+ FusedAdamStep (project)", dict(fused_adam=True, fused_soft=True, block=True, compile=True,
                                           cpp_wrapper=True, short_adam=True)),
        # agent.fast_path=false: every private-API lever off, compiled with Dynamo's default guards
        ("public path (fast_path=false)", dict(fused_adam=True, fused_soft=False, block=False, compile=True,
                                               cpp_wrapper=True, tensor_guards=False)),
    ]
    # Build every variant first (Dynamo keeps one compiled graph per set of compile options, so
    # each variant runs its own), then time them in turn within each repeat.
    steps, first_call = {"plain_torchrl": _plain_loop(rb)}, {}
    for name, kw in levers:
        t0 = time.perf_counter()
        steps[name] = _lever_loop(rb, **kw)
        steps[name]()  # the first call compiles
        first_call[name] = time.perf_counter() - t0
    # Training runs at the config's torch threads (1: README, Performance); the levers above run
    # at the machine's 2. Both ends again at 1 thread, so that the headline has its reference.
    threads = TrainConfig().threads
    steps[f"plain_torchrl, {threads} thread"] = _at_threads(steps["plain_torchrl"], threads)
    steps[f"project, {threads} thread"] = _at_threads(steps["+ FusedAdamStep (project)"], threads)
    steps[f"public path, {threads} thread"] = _at_threads(steps["public path (fast_path=false)"], threads)
    results = _rates(steps)
    for name, t in first_call.items():
        results[name]["first_call_s"] = t
    _training(1.0, episodes=50)  # warm the compile caches
    results["training_utd_1"] = _training(1.0)
    results["training_utd_default"] = _training(TrainConfig().agent.utd)
    print(f"{'variant':32s} {'updates/s':>10s} {'ms/update':>10s}")
    for name in steps:
        r = results[name]
        print(f"{name:32s} {r['updates_per_s']:10.0f} {r['ms_per_update']:10.3f}")
    headline = {}
    for label, project, plain in (("as training runs it", f"project, {threads} thread", f"plain_torchrl, {threads} thread"),
                                  ("public path, as training runs it", f"public path, {threads} thread",
                                   f"plain_torchrl, {threads} thread"),
                                  (f"at {torch.get_num_threads()} threads", "+ FusedAdamStep (project)", "plain_torchrl")):
        best, ref = results[project]["updates_per_s"], results[plain]["updates_per_s"]
        headline[label] = {"variant": project, "updates_per_s": best, "plain_torchrl_updates_per_s": ref,
                           "speedup_vs_plain": best / ref, "meets_target": best >= 1000.0}
        print(f"project {label}: {best:.0f}/s, {best / ref:.2f}x plain TorchRL at the same threads; "
              f"target >= 1000/s: {verdict(best, 1000, True)}")
    results["target_updates_per_s"] = 1000.0
    results["headline"] = headline
    for k in ("training_utd_1", "training_utd_default"):
        r = results[k]
        print(f"{k}: utd {r['utd']}, {r['threads']} thread(s), {r['frames_per_s']:.0f} frames/s, "
              f"{r['updates_per_s']:.0f} updates/s ({r['episodes']} episodes in {r['wall_s']:.1f} s)")
    write_results("train_throughput", results)
    return results


if __name__ == "__main__":
    main()
