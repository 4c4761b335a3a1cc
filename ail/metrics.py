"""What a run leaves in its folder: `metrics.csv` (one row per evaluation, flushed as written),
`summary.json` (written atomically at the end), and optionally a wandb run with the same keys.
"""

import csv
import hashlib
import io
import json
import logging
import math
import os
import sys
import time
from collections import defaultdict
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from ail import PROJECT_ROOT, run_folder
from ail.config import ADDED_KEYS, SEED_NEUTRAL_KEYS, flatten
from ail.demonstrations import imitated_sha256
from ail.files import atomic_write_bytes
from ail.provenance import provenance

# Every column of metrics.csv, in order. Training signals are means since the previous row.
COLUMNS = (
    "step",
    "eval_return",
    "eval_return_std",
    "normalized_return",
    "eval_length",
    "train_return",
    "train_length",
    "discriminator/loss",
    "discriminator/gradient_penalty",
    "discriminator/d_expert",
    "discriminator/d_policy",
    "reward/shaped_mean",
    "reward/normalized_mean",
    "reward/return_std",
    "reward/absorbing_shaped",  # absorbing=true: the shaped reward of the absorbing state
    "rl/actor_loss",
    "rl/critic_loss",
    "rl/approx_kl",
    "time",
    "steps_per_s",
)
WALL_CLOCK_COLUMNS = ("time", "steps_per_s")
FINAL_WINDOW = 5  # the final normalized return is the mean of the last 5 evaluations

log = logging.getLogger("ail.train")


def algo_name(cfg: DictConfig) -> str:
    """gail_ppo, wgail_td3, ...; `td3`/`ppo` alone for the environment's reward."""
    if cfg.reward.shape is None:
        return cfg.rl.name
    prefix = "wgail" if cfg.discriminator.name == "wgan" else "gail"
    return f"{prefix}_{cfg.rl.name}"


def normalized(value: float, anchors: dict | None) -> float:
    """(R - R_random) / (R_expert - R_random), NaN when there are no anchors."""
    if not anchors:
        return math.nan
    return (value - anchors["random_return_mean"]) / (
        anchors["expert_return_mean"] - anchors["random_return_mean"]
    )


class IntervalMeans:
    """Means of the training signals reported since the last `pop`."""

    def __init__(self):
        self.sums, self.counts = defaultdict(float), defaultdict(int)

    def add(self, metrics: dict[str, float]) -> None:
        for key, value in metrics.items():
            self.sums[key] += float(value)
            self.counts[key] += 1

    def pop(self) -> dict[str, float]:
        means = {k: self.sums[k] / self.counts[k] for k in self.sums}
        self.sums.clear()
        self.counts.clear()
        return means

    def state_dict(self) -> dict:
        return {"sums": dict(self.sums), "counts": dict(self.counts)}

    def load_state_dict(self, state: dict) -> None:
        self.sums.update(state["sums"])
        self.counts.update(state["counts"])


def wandb_id(out_dir: Path) -> str:
    """The run folder's wandb id: the same on every resume of the run in that folder."""
    return hashlib.sha1(str(Path(out_dir).resolve()).encode()).hexdigest()[:16]


def wandb_group(cfg: DictConfig, out_dir: Path) -> str:
    """`<sweep>/<env>-<algo>-<reward>-experts<N>-<hash>`: the sweep folder the run belongs to,
    and a hash of everything in its config but the seed, so a group holds only seeds."""
    settings = flatten(OmegaConf.to_container(cfg, resolve=True))
    identity = {k: v for k, v in settings.items() if k not in SEED_NEUTRAL_KEYS}
    for key, old_value in ADDED_KEYS.items():  # the groups of runs from before the key stay
        if key in identity and identity[key] == old_value:
            del identity[key]
    text = json.dumps(identity, sort_keys=True, default=str)
    digest = hashlib.sha1(text.encode()).hexdigest()[:8]
    what = f"{cfg.env.name}-{algo_name(cfg)}-{cfg.reward.name}-experts{cfg.experts}"
    return f"{Path(out_dir).resolve().parent.name}/{what}-{digest}"


def recorded(folder: Path) -> str:
    """A run folder as its config.yaml records it: relative to the project's root where it
    lies inside it (a committed record then reads the same on every clone), else absolute."""
    folder = Path(folder).resolve()
    try:
        return folder.relative_to(PROJECT_ROOT.resolve()).as_posix()
    except ValueError:
        return str(folder)


def run_segments(
    resume_step: int | None, saved: list[dict] | None, refilled_replay_buffer: bool = False
) -> list[dict]:
    """What made each part of a run: `{"from_step", "provenance"}` for each start of it (from
    step 0 or a checkpoint) whose steps it kept, this one's last. `saved`: the segments a
    resumed checkpoint holds (None for a checkpoint saved before they were kept, whose earlier
    steps' provenance is then `None`: not recorded); one that starts at the resumed step itself
    computed none of them. A resumed start also says whether it resumed TD3 without its replay
    buffer (a portable copy), so that the run goes on unlike an uninterrupted one:
    `"refilled_replay_buffer"` (false for an exact resume; absent from starts recorded before
    it was kept, which wrote it only when true)."""
    current = {"from_step": resume_step or 0, "provenance": provenance()}
    if not resume_step:
        return [current]
    current["refilled_replay_buffer"] = refilled_replay_buffer
    earlier = saved if saved is not None else [{"from_step": 0, "provenance": None}]
    return [*(s for s in earlier if s["from_step"] < resume_step), current]


def normalized_again(rows: list[dict], anchors: dict | None) -> bool:
    """Whether a resumed run's kept `rows` were normalized by other anchors than `anchors` (its
    task's expert returns re-evaluated since its last start); then every row's
    normalized_return is computed again from its eval_return, in place, so that one run's rows
    never mix two normalizations."""
    evaluated = [row for row in rows if "eval_return" in row]
    now = [normalized(row["eval_return"], anchors) for row in evaluated]
    was = [row.get("normalized_return", math.nan) for row in evaluated]
    if all(math.isclose(a, b, rel_tol=1e-12) or math.isnan(a) and math.isnan(b)
           for a, b in zip(now, was, strict=True)):  # fmt: skip
        return False
    for row, value in zip(evaluated, now, strict=True):
        row["normalized_return"] = value
    return True


class RunRecorder:
    def __init__(
        self,
        out_dir: Path,
        cfg: DictConfig,
        anchors: dict | None,
        resume_step: int | None = None,
        segments: list[dict] | None = None,
        refilled_replay_buffer: bool = False,
    ):
        """A fresh metrics.csv, or with `resume_step` the rows up to that step of the old one
        (rows a killed run wrote after its last checkpoint are dropped); `segments`: those of
        the checkpoint it resumes, `refilled_replay_buffer`: whether it holds no replay buffer
        (`run_segments`)."""
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.cfg = cfg
        self.anchors = anchors
        self.rows: list[dict] = []
        path = self.out_dir / run_folder.METRICS
        if resume_step is not None and path.exists():
            with open(path, newline="") as f:
                self.rows = [_parse(r) for r in csv.DictReader(f) if int(r["step"]) <= resume_step]
            if normalized_again(self.rows, anchors):
                log.warning(
                    "%s: the rows it kept were normalized by other anchors than its task's "
                    "expert folder holds now (expert return %s, random return %s; re-evaluated "
                    "since): all its rows are normalized by these", self.out_dir,
                    *((anchors or {}).get(k) for k in ("expert_return_mean", "random_return_mean")),
                )  # fmt: skip
        self.start = time.time() - (self.rows[-1]["time"] if self.rows else 0.0)
        saved = OmegaConf.to_container(cfg, resolve=True) | {"output_dir": recorded(self.out_dir)}
        config = OmegaConf.to_yaml(saved).encode()
        atomic_write_bytes(self.out_dir / run_folder.CONFIG, lambda f: f.write(config))
        # The header and the kept rows in one write: a kill leaves the old file or the new one,
        # never a header without the rows the next resume would read.
        text = io.StringIO()
        text.write(",".join(COLUMNS) + "\n")
        csv.DictWriter(text, fieldnames=COLUMNS, restval="").writerows(self.rows)
        atomic_write_bytes(path, lambda f: f.write(text.getvalue().encode()))
        self.path = path
        self.segments = run_segments(resume_step, segments, refilled_replay_buffer)
        self.provenance = self.segments[-1]["provenance"]  # the code and installs of this process
        self.wandb = self._start_wandb() if cfg.logger.name == "wandb" else None

    def _append(self, rows: list[dict]) -> None:
        """Rows on disk as soon as they are written; no file stays open between evaluations,
        so a run that stops on an error leaves nothing half-written or open."""
        with open(self.path, "a", newline="") as f:
            csv.DictWriter(f, fieldnames=COLUMNS, restval="").writerows(rows)

    def _start_wandb(self):
        import wandb

        cfg = self.cfg
        what = f"{cfg.env.name}-{algo_name(cfg)}-{cfg.reward.name}-experts{cfg.experts}"
        return wandb.init(
            project=cfg.logger.project,
            id=wandb_id(self.out_dir),  # a resumed run continues the same wandb run
            resume="allow",
            # A population's later members each get a run of their own (wandb would return
            # the active one); a lone run keeps wandb's default.
            reinit="create_new" if wandb.run is not None else "default",
            group=cfg.logger.group or wandb_group(cfg, self.out_dir),
            name=f"{what}-s{cfg.seed}",
            tags=[cfg.env.name, algo_name(cfg), cfg.reward.name, f"experts={cfg.experts}"],
            mode=cfg.logger.mode or os.environ.get("WANDB_MODE") or "offline",
            dir=str(self.out_dir),
            config={**OmegaConf.to_container(cfg, resolve=True), "provenance": self.provenance},
        )

    def log(self, step: int, eval_stats: dict[str, float], train_stats: dict[str, float]) -> dict:
        elapsed = time.time() - self.start
        row = {
            "step": step,
            **eval_stats,
            "normalized_return": normalized(eval_stats["eval_return"], self.anchors),
            **train_stats,
            "time": round(elapsed, 3),
            "steps_per_s": round(step / max(elapsed, 1e-9), 1),
        }
        unknown = set(row) - set(COLUMNS)
        if unknown:
            raise KeyError(f"metrics without a metrics.csv column: {sorted(unknown)}")
        self._append([row])
        self.rows.append(row)
        if self.wandb is not None:
            self.wandb.log({k: v for k, v in row.items() if k != "step"}, step=step)
        return row

    def finish(self, steps: int, overrides: list[str], resumed_from: int | None = None) -> dict:
        tail = [r["normalized_return"] for r in self.rows[-FINAL_WINDOW:]]
        all_norm = [r["normalized_return"] for r in self.rows]
        summary = {
            "env": self.cfg.env.name,
            "algo": algo_name(self.cfg),
            "reward": self.cfg.reward.name,
            "experts": self.cfg.experts,
            "seed": self.cfg.seed,
            "steps": steps,
            "evaluations": len(self.rows),
            "final_return": _mean([r["eval_return"] for r in self.rows[-FINAL_WINDOW:]]),
            "final_normalized_return": _mean(tail),
            "best_normalized_return": max(all_norm) if all_norm else math.nan,
            "wall_time_s": round(time.time() - self.start, 2),
            "resumed_from_step": resumed_from,
            "overrides": overrides,
            "provenance": self.provenance,  # the process that finished it
            # the expert data it imitated (a checkpoint resumes only with it); None on the
            # environment's reward
            "demonstrations_sha256": imitated_sha256(self.cfg, self.anchors),
            # a start at the last step (killed between its last checkpoint and its summary)
            # computed nothing
            "segments": [s for s in self.segments if s["from_step"] < steps],
        }
        text = json.dumps(summary, indent=2, allow_nan=True).encode()
        atomic_write_bytes(self.out_dir / run_folder.SUMMARY, lambda f: f.write(text))
        if self.wandb is not None:
            unlogged = ("overrides", "provenance", "segments", "demonstrations_sha256")
            kept = {k: v for k, v in summary.items() if k not in unlogged}
            self.wandb.summary.update(kept)
            self.wandb.finish()
        return summary


def _parse(row: dict[str, str]) -> dict:
    """A metrics.csv row read back: numbers as numbers, empty cells dropped."""
    return {k: int(v) if k == "step" else float(v) for k, v in row.items() if v != ""}


def _mean(values: list[float]) -> float:
    return sum(values) / len(values) if values else math.nan


class Progress:
    """Periodic progress lines through `logging` (so Hydra's <job>.log keeps them): steps, the
    rate over the last interval, the ETA at that rate, and the last evaluation's raw and
    normalized return. An interval that began before the learner was learning (TD3's uniform
    warm-up, far faster than its learning) gives no ETA: its rate says nothing of the rest."""

    def __init__(
        self, total: int, every: int, label: str, anchors: dict | None, initial: int = 0,
        learning: bool = True,
    ):  # fmt: skip
        self.total, self.every, self.label, self.anchors = total, every, label, anchors
        self.next_line = (initial // every + 1) * every
        self.last_return = math.nan
        self.mark = (initial, time.time(), learning)  # (steps, time, learning) at the last line

    def update(self, steps: int, eval_return: float | None = None, learning: bool = True) -> None:
        if eval_return is not None:
            self.last_return = eval_return
        if steps < self.next_line and steps < self.total:
            return
        now = time.time()
        rate = (steps - self.mark[0]) / max(now - self.mark[1], 1e-9)
        eta = max(self.total - steps, 0) / max(rate, 1e-9)
        eta_text = f"eta {eta / 60:.1f} min" if self.mark[2] else "eta after the warm-up"
        self.mark = (steps, now, learning)
        log.info(
            "[%s] step %d/%d | %.0f steps/s | eval_return %.1f (normalized %.3f) | %s",
            self.label, steps, self.total, rate, self.last_return,
            normalized(self.last_return, self.anchors), eta_text,
        )  # fmt: skip
        while self.next_line <= steps:
            self.next_line += self.every


def console_logging() -> None:
    """Show the `ail` loggers' lines on stdout where nobody configured logging (train() called
    from a script, the experts CLI); under Hydra its own handlers write console and file."""
    if not logging.getLogger().handlers and not logging.getLogger("ail").handlers:
        handler = logging.StreamHandler(sys.stdout)
        handler.setFormatter(logging.Formatter("%(message)s"))
        logging.getLogger("ail").addHandler(handler)
    logging.getLogger("ail").setLevel(logging.INFO)
    # TorchRL's own stdout handler colours its INFO lines (a replay buffer's allocation), which
    # then land as escape codes in every redirected log; its warnings still show.
    logging.getLogger("torchrl").setLevel(logging.WARNING)
