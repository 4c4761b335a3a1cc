"""When the discriminator updates and how much: the schedule of the paper's codes (Kostrikov's
for PPO, DOIL's for TD3), from `discriminator.*` and the number of expert samples."""

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the loop's counters; importing ail.checkpoints would pull in the learners
    from ail.checkpoints import Counters


def discriminator_due(d_cfg, counters: "Counters") -> bool:
    """Once at each multiple of `update_every` from `start_steps` on (DOIL: 20480 for 20000)."""
    index = counters.steps // d_cfg.update_every
    first = (d_cfg.start_steps - 1) // d_cfg.update_every + 1
    return index >= first and index > counters.discriminator_interval


def discriminator_schedule(d_cfg, updates_done: int, expert_samples: int) -> tuple[int, int]:
    """(batch size, gradient steps) of the next discriminator update: `epochs` epochs
    (`warmup_epochs` for the first `warmup_updates` updates), each of as many batches as
    `epoch_over` says, with batches no larger than the expert data."""
    batch = min(d_cfg.batch_size, expert_samples)
    per_epoch = {
        "min": min(d_cfg.update_every // batch, expert_samples // batch),
        "expert": expert_samples // batch,
        "policy": d_cfg.update_every // batch,
    }[d_cfg.epoch_over]
    epochs = d_cfg.warmup_epochs if updates_done < d_cfg.warmup_updates else d_cfg.epochs
    return batch, max(per_epoch, 1) * epochs


def discriminator_schedules(d_cfg, expert_samples: int) -> tuple:
    """The schedules of warm-up and later updates, for `expert_samples` expert samples."""
    return tuple(
        discriminator_schedule(d_cfg, done, expert_samples) for done in (0, d_cfg.warmup_updates)
    )
