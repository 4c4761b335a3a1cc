"""Members: the runs a population trains side by side, one seed each.

Every trained module keeps its members' tensors stacked on a leading member dimension, member
by member (member m owns rows [m*k, (m+1)*k) where a tensor has k rows per member), so one
batched call serves all members while their parameters, statistics and optimizer moments stay
their own. A single run is a population of one. Each member draws from its own
`torch.Generator`, so what a member draws does not depend on which other members it runs with.
"""

import torch
from tensordict import TensorDictBase
from torch import nn

# What a member owns rows of (TD3's replay buffer is a TensorDict).
ROWS = (torch.Tensor, TensorDictBase)


def generators(seeds: list[int]) -> list[torch.Generator]:
    """One generator per member, seeded from the member's seed: a member's draws in training
    come from it, so its run does not depend on the population it is in."""
    return [torch.Generator().manual_seed(int(seed) * 1_000_003 + 17) for seed in seeds]


def rand(gens: list[torch.Generator], *shape: int) -> torch.Tensor:
    """Uniform [0, 1) samples [members, *shape], member m's from gens[m]."""
    return torch.stack([torch.rand(shape, generator=g) for g in gens])


def randn(gens: list[torch.Generator], *shape: int) -> torch.Tensor:
    """Standard normal samples [members, *shape], member m's from gens[m]."""
    return torch.stack([torch.randn(shape, generator=g) for g in gens])


def randperm(gens: list[torch.Generator], n: int) -> torch.Tensor:
    """A permutation of range(n) per member, [members, n]."""
    return torch.stack([torch.randperm(n, generator=g) for g in gens])


def shuffled_batches(gens: list[torch.Generator], sizes: list[int], batch_size: int, count: int):
    """`count` minibatches of row indices [members, batch_size], member m's from shuffled passes
    over its `sizes[m]` rows, each pass without replacement and without its short last batch
    (a data loader's epochs). Lazy: a member draws its next pass's permutation from gens[m]
    when its last one runs out, so its draws interleave with its other draws in the order the
    batches are used."""
    if count > 0 and min(sizes) < batch_size:  # a pass would never yield: an endless loop
        raise ValueError(f"{min(sizes)} rows make no minibatch of {batch_size}")
    passes: list[list[torch.Tensor]] = [[] for _ in gens]
    for _ in range(count):
        for generator, size, batches in zip(gens, sizes, passes, strict=True):
            if not batches:
                order = torch.randperm(size, generator=generator)
                batches.extend(order[: size // batch_size * batch_size].split(batch_size))
                batches.reverse()
        yield torch.stack([batches.pop() for batches in passes])


def gather_rows(data: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """Member m's rows index[m] of data[m]: [members, n, ...], [members, k] -> [members, k, ...]."""
    return data[torch.arange(data.shape[0], device=data.device)[:, None], index.to(data.device)]


def member_state(state, member: int, members: int):
    """Member `member`'s part of a stacked state (nested dicts/lists of tensors and
    TensorDicts): every tensor's rows of that member; scalars and 0-dim tensors (e.g. Adam's
    step, shared in lockstep) as they are."""
    if isinstance(state, dict):
        return {key: member_state(value, member, members) for key, value in state.items()}
    if isinstance(state, (list, tuple)):
        return type(state)(member_state(value, member, members) for value in state)
    if isinstance(state, ROWS) and state.dim() > 0 and members > 1:
        rows, rest = divmod(state.shape[0], members)
        if rest:
            raise ValueError(f"a state tensor of {state.shape[0]} rows is not {members} members'")
        return state[member * rows : (member + 1) * rows].clone()
    return state


def stack_member_states(states: list):
    """The stacked state of several members' states (`member_state`'s inverse)."""
    first = states[0]
    if isinstance(first, dict):
        return {key: stack_member_states([s[key] for s in states]) for key in first}
    if isinstance(first, (list, tuple)):
        return type(first)(stack_member_states(list(parts)) for parts in zip(*states, strict=True))
    if isinstance(first, ROWS) and first.dim() > 0 and len(states) > 1:
        return torch.cat(states)
    return first


@torch.no_grad()
def clip_grad_norm_per_member_(parameters: list[nn.Parameter], max_norm: float, members: int):
    """`nn.utils.clip_grad_norm_` for each member on its own rows of every parameter: one
    member's large gradient never scales another's. Returns the norms before clipping, [members]."""
    grads = [p.grad for p in parameters if p.grad is not None]
    squares = sum(g.reshape(members, -1).square().sum(1) for g in grads)
    norms = squares.sqrt()
    scale = (max_norm / (norms + 1e-6)).clamp(max=1.0)
    for g in grads:
        g.view(members, -1).mul_(scale[:, None])
    return norms
