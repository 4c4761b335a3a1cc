"""The TD3 update against this CPU's matmul limit (part of `make bench`): its FLOPs, the
batched-matmul peak of its shapes in fp32 and bf16, and a per-op profile of where a stacked
update's time goes.

A CPU without native bf16 arithmetic (no AVX512-BF16, no AMX) runs bf16 matmuls through a
slow fallback (measured: 1.3 GFLOP/s against 80 in fp32 on an AVX2 core), so there the bf16
variants run only a few updates: enough for their rate and profile, not for minutes.
"""

import time

import torch
from torch.profiler import ProfilerActivity, profile

from ail import mkl
from ail.networks import matmul_precision, native_bf16
from ail.provenance import cpu_flags, cpu_generation, cpu_model

# Profiled ops by what they do; self times, so nested ops are not counted twice.
OP_KINDS = {
    "matmul": ("aten::bmm", "aten::baddbmm", "aten::addmm", "aten::addmm_", "aten::mm"),
    "casts": ("aten::copy_", "aten::_to_copy"),
    "activations": ("aten::relu_", "aten::relu", "aten::clamp_min_", "aten::clamp_min",
                    "aten::threshold_backward", "aten::tanh_", "aten::tanh",
                    "aten::tanh_backward"),
    "optimizer": ("aten::_fused_adam_", "Optimizer.step#Adam.step",
                  "Optimizer.zero_grad#Adam.zero_grad", "aten::fill_"),
    "target_update": ("aten::_foreach_lerp_", "aten::lerp_"),
    "replay_sampling": ("aten::index", "aten::randint", "aten::random_"),
}  # fmt: skip
KINDS = (*OP_KINDS, "other")
PEAK_SHAPE = (5, 256, 256, 256)  # members x batch x hidden x hidden: the critics' hidden layer


def cpu() -> dict:
    """What this CPU offers the updates: its model, its family and model numbers (two "AMD
    EPYC" differ threefold in fp32), the features that decide bf16's speed
    (`ail.provenance.CPU_FLAGS`), the vector ISA torch dispatches to, whether it has bf16
    arithmetic (without it bf16 runs emulated, far slower than fp32), and whether this process
    loaded `ail.mkl`'s library, which bypasses MKL's vendor check."""
    return {
        "model": cpu_model(),
        "generation": cpu_generation(),
        "flags": cpu_flags(),
        "torch_capability": torch.backends.cpu.get_cpu_capability(),
        "native_bf16": native_bf16(),
        "mkl_vendor_check_bypassed": mkl.vendor_check_bypassed(),
    }


def update_gflop(obs_dim: int, action_dim: int, hidden: list[int], batch: int) -> float:
    """GFLOP of one member's TD3 update as `ail.td3` computes it: the target actor and twin
    target critics forward; the twin critics forward and backward (weight gradients of every
    layer, input gradients of all but the first); every second update the actor forward and
    backward through its first critic (input gradients only: the critic's weights are not
    trained by the actor loss)."""

    def layers(sizes):
        return list(zip(sizes[:-1], sizes[1:], strict=True))

    def forward(sizes):  # 2 * batch * fan_in * fan_out per layer
        return sum(2 * batch * i * o for i, o in layers(sizes))

    actor = [obs_dim, *hidden, action_dim]
    critic = [obs_dim + action_dim, *hidden, 1]
    critic_backward = forward(critic) + forward(critic[1:])  # weights; inputs past layer 1
    targets = forward(actor) + 2 * forward(critic)
    critics = 2 * (forward(critic) + critic_backward)
    actor_step = (
        forward(actor) + forward(critic)  # pi(s), then Q1(s, pi(s))
        + forward(critic)  # Q1's input gradients, down to the action
        + forward(actor) + forward(actor[1:])  # the actor's weight and input gradients
    )  # fmt: skip
    return (targets + critics + actor_step / 2) / 1e9


def bmm_peak_gflops(dtype: torch.dtype, seconds: float = 1.0) -> float:
    """GFLOP/s of `torch.bmm` at PEAK_SHAPE in `dtype` on one thread, best of its repeats."""
    members, m, k, n = PEAK_SHAPE
    a, b = torch.randn(members, m, k, dtype=dtype), torch.randn(members, k, n, dtype=dtype)
    torch.bmm(a, b)
    best, deadline = 0.0, time.perf_counter() + seconds
    while time.perf_counter() < deadline:
        start = time.perf_counter()
        torch.bmm(a, b)
        best = max(best, 2 * members * m * k * n / (time.perf_counter() - start) / 1e9)
    return best


def op_shares(run, calls: int) -> dict:
    """Share of the profiled time per kind of op (OP_KINDS) of `run(calls)`, after a
    `run(1)` that keeps allocations and first-call costs out, with the ops that took the
    most time and the profiled milliseconds per call."""
    run(1)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        run(calls)
    seconds = {kind: 0.0 for kind in KINDS}
    ops = {}
    for event in prof.key_averages():
        if event.key.startswith("autograd::engine::evaluate_function"):
            continue  # ranges around backward ops, whose own ops are counted
        self_s = event.self_cpu_time_total / 1e6
        kind = next((k for k, names in OP_KINDS.items() if event.key in names), "other")
        seconds[kind] += self_s
        ops[event.key] = ops.get(event.key, 0.0) + self_s
    total = sum(seconds.values())
    top = sorted(ops.items(), key=lambda item: -item[1])[:8]
    return {
        "calls": calls,
        "shares": {kind: round(s / total, 4) for kind, s in seconds.items()},
        "top_ops": {name: round(s / total, 4) for name, s in top},
        "profiled_ms_per_call": round(1000 * total / calls, 3),
    }


def profile_update(td3, updates: int, precision: str) -> dict:
    """Where a stacked `TD3.update`'s time goes (`op_shares`), over `updates` updates in
    `precision`."""

    def run(n):
        td3.updates_owed = n
        with matmul_precision(precision):
            td3.update(lambda sample: sample["next", "reward"], n)

    return op_shares(run, updates)


def profile_discriminator(obs_dim: int, action_dim: int, members: int, steps: int) -> dict:
    """Where the TD3 path's two discriminator costs go (`op_shares`), for a population of
    `members` with the default discriminator (2x100 tanh, gradient penalty 10) on random data:
    `update`, one gradient step on 128 policy against 128 expert pairs (DOIL's schedule
    takes about one such step per env step), and `relabel`, the shaped, normalized reward of
    one TD3 minibatch of 256 (one per env step)."""
    from tensordict import TensorDict

    from ail import members as members_
    from ail.discriminator import Discriminator
    from ail.rewards import DiscriminatorReward, ReturnScaler, positive_log

    gens = members_.generators(range(members))
    discriminator = Discriminator(obs_dim, action_dim, None, "gan", generators=gens)

    def pairs(n, batch):
        return [
            (torch.randn(members, batch, obs_dim), torch.rand(members, batch, action_dim))
            for _ in range(n)
        ]

    def update(n):
        discriminator.update(pairs(n, 128), pairs(n, 128))

    scaler = ReturnScaler(0.99, members)
    scaler.update(torch.rand(members, 64), torch.zeros(members, 64, dtype=torch.bool))
    reward = DiscriminatorReward([positive_log], discriminator, scaler)
    ((obs, action),) = pairs(1, 256)
    minibatch = TensorDict({"observation": obs, "action": action}, [members, 256])

    def relabel(n):
        for _ in range(n):
            reward(minibatch)

    return {"update": op_shares(update, steps), "relabel": op_shares(relabel, steps)}
