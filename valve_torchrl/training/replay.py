"""The replay buffer: TorchRL's ``TensorDictReplayBuffer`` with the configured ``Sampler``.

Every batch is drawn by the buffer's sampler (``agent.sampler``, built by
``hydra.utils.instantiate``: TorchRL's ``RandomSampler`` by default, ``PrioritizedSampler`` or any
other ``Sampler`` by config). How the draws are grouped depends on the sampler:

- a ``RandomSampler`` draws i.i.d. uniform indices with no state, so the batches of all the
  updates that follow a collector batch are one ``rb.sample(n_updates * batch_size)``, viewed as
  ``n_updates`` batches: the same indices as ``n_updates`` calls of ``rb.sample(batch_size)`` (one
  ``torch.randint`` stream, tested), at the cost of one call instead of ``n_updates`` (a call costs
  about 0.4 ms, a third of a whole update here). That is the fast path, and ``agent.fast_path=false``
  turns it off;
- any other sampler is called once per update, and a sampler that takes priorities
  (``PrioritizedSampler`` and kin: one that overrides ``Sampler.update_priority``) gets each
  batch's TD errors back after its update, with the batch's ``priority_weight`` passed to the loss.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import torch
from hydra.utils import get_class, instantiate
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import Sampler

from valve_torchrl.checkpoint import CheckpointError

__all__ = ["dump_replay", "load_replay", "make_replay_buffer", "prioritized", "prioritized_sampler", "replay_updates",
           "update_options"]


def make_replay_buffer(buffer_size: int, sampler: dict[str, Any]) -> TensorDictReplayBuffer:
    """A ``LazyTensorStorage`` of ``buffer_size`` transitions behind the ``sampler`` config's Sampler."""
    built = instantiate(sampler)
    if not isinstance(built, Sampler):
        raise TypeError(f"agent.sampler must build a torchrl.data Sampler, got {type(built).__name__}")
    # No batch_size here: every draw names its own (a block or one batch).
    return TensorDictReplayBuffer(storage=LazyTensorStorage(buffer_size), sampler=built)


def prioritized(rb: TensorDictReplayBuffer) -> bool:
    """Whether the buffer's sampler takes priorities back (it overrides ``update_priority``)."""
    return _takes_priorities(type(rb.sampler))


def prioritized_sampler(sampler: dict[str, Any]) -> bool:
    """Whether the ``agent.sampler`` config's class takes priorities back, without building it
    (a prioritized sampler allocates its trees at construction)."""
    return _takes_priorities(get_class(sampler["_target_"]))


def _takes_priorities(cls: type) -> bool:
    return cls.update_priority is not Sampler.update_priority


def replay_updates(rb: TensorDictReplayBuffer, update: Callable[..., tuple], n_updates: int, batch_size: int,
                   keys: tuple, *, blocks: bool = True) -> Iterator[tuple]:
    """Run ``n_updates`` updates on batches the buffer's sampler draws; yields each one's losses.

    ``update`` takes the tensors of ``keys`` (then ``priority_weight`` for a prioritized sampler)
    and returns its losses (then the TD errors for a prioritized sampler). ``blocks`` allows the
    one-draw block of a ``RandomSampler`` (see the module doc).
    """
    if n_updates == 0:
        return
    if blocks and type(rb.sampler) is RandomSampler:  # exactly: a subclass may keep state
        block = rb.sample(n_updates * batch_size)
        tensors = [block.get(k).reshape(n_updates, batch_size, *block.get(k).shape[1:]) for k in keys]
        for i in range(n_updates):
            yield update(*(t[i] for t in tensors))
        return
    with_priority = prioritized(rb)
    for _ in range(n_updates):
        batch = rb.sample(batch_size)
        if not with_priority:
            yield update(*(batch.get(k) for k in keys))
            continue
        *losses, td_error = update(*(batch.get(k) for k in keys), batch.get("priority_weight"))
        rb.update_priority(batch.get("index"), td_error.detach().reshape(batch_size, -1).sum(-1))
        yield tuple(losses)


def dump_replay(rb: TensorDictReplayBuffer) -> dict:
    """The stored transitions as plain containers (the checkpoint's ``replay`` entry), in slot
    order, with the writer's state (where the next transition goes: a buffer that has wrapped
    overwrites its oldest slot, not slot 0) and the sampler's (a ``SamplerWithoutReplacement``'s
    pass, for one); TorchRL's own ``state_dict`` of each."""
    n = len(rb)
    if n == 0:
        return {"size": 0}
    return {"size": n, "data": rb.storage[torch.arange(n)].to_dict(), "writer": dict(rb.writer.state_dict()),
            "sampler": dict(rb.sampler.state_dict())}


def load_replay(rb: TensorDictReplayBuffer, dumped: dict) -> None:
    """Put :func:`dump_replay`'s transitions back in their slots, and its writer's and sampler's
    state (a checkpoint older than them: the writer after the transitions, as written in order)."""
    if dumped.get("size", 0) == 0:
        return
    data = TensorDict.from_dict(dumped["data"], batch_size=[dumped["size"]])
    if data.batch_size != torch.Size([dumped["size"]]):
        raise CheckpointError("checkpoint: the stored replay buffer is inconsistent")
    rb.extend(data)  # slots 0..n-1, in order: the same layout
    if dumped.get("writer"):
        rb.writer.load_state_dict(dumped["writer"])
    if dumped.get("sampler"):
        rb.sampler.load_state_dict(dumped["sampler"])


def update_options(rb: TensorDictReplayBuffer) -> dict[str, Any]:
    """``make_update`` options the buffer's sampler needs: priority weights in, TD errors out."""
    return {"extra_keys": ("priority_weight",), "td_error": True} if prioritized(rb) else {}
